"""Entry point kept where the README has always put it: ``python -m motion_transition.transition``
(the command line of :mod:`motion_transition.inference.cli`) and
``from motion_transition.transition import TransitionGenerator``. No code of its own; the
library never imports it."""

import sys

from motion_transition.inference.cli import main
from motion_transition.inference.transition import TransitionError, TransitionGenerator

__all__ = ["TransitionGenerator", "TransitionError", "main"]

if __name__ == "__main__":
    sys.exit(main())
