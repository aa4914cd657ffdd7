"""``python -m motion_transition.study``: the study runner's command line."""

import sys

from motion_transition.study.runner import main

sys.exit(main())
