"""Entry point kept where the README has always put it:
``from motion_transition.fast_inference import FastGenerator``. The code lives in
:mod:`motion_transition.inference` (``fast``, ``stepper``, ``export``, ``cost``); the library
never imports this module."""

from motion_transition.inference.export import OnnxStepper, export_onnx
from motion_transition.inference.fast import BACKENDS, FastGenerator
from motion_transition.inference.stepper import FastStepper

__all__ = ["FastGenerator", "FastStepper", "OnnxStepper", "export_onnx", "BACKENDS"]
