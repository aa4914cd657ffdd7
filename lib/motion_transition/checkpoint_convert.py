"""Entry point: ``python -m motion_transition.checkpoint_convert OLD.pt [--out NEW.pt]``, the
command line of :mod:`motion_transition.models.convert`. No code of its own; the library never
imports it."""

import sys

from motion_transition.models.convert import main

if __name__ == "__main__":
    sys.exit(main())
