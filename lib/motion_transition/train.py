"""Entry point kept where the README has always put it: ``python -m motion_transition.train``
(also under ``torchrun``), the command line of :mod:`motion_transition.training.cli`. The
library never imports it."""

from motion_transition.training.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
