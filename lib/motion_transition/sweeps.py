"""Entry point kept where the README has always put it: ``python -m motion_transition.sweeps``,
the command line of :mod:`motion_transition.study.sweep_cli`. The library never imports it."""

import sys

from motion_transition.study.sweep_cli import main

if __name__ == "__main__":
    sys.exit(main())
