"""Reproducibility study of Tang et al. 2022, "Real-time Controllable Motion Transition for
Characters". Conventions: :mod:`motion_transition.conventions`."""

__version__ = "0.1.0"
