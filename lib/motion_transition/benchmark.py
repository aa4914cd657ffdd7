"""Entry point kept where the README has always put it: ``python -m motion_transition.benchmark``,
the command line of :mod:`motion_transition.evaluation.benchmark`. The library never imports it."""

import sys

from motion_transition.evaluation.benchmark import main

if __name__ == "__main__":
    sys.exit(main())
