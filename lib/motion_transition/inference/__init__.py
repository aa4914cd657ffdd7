"""Running a trained sampler: the generator API (:mod:`.transition`), the fast exact stepper
(:mod:`.stepper`), ONNX/TorchScript export (:mod:`.export`), the compact and int8 real-time
graphs and the bound loop (:mod:`.realtime`), the backend-choosing generator (:mod:`.fast`),
per-frame cost counting (:mod:`.cost`) and the command line (:mod:`.cli`).
Imports the model and data layers, never training or evaluation."""

_PUBLIC = {"TransitionGenerator": "motion_transition.inference.transition",
           "TransitionError": "motion_transition.inference.transition",
           "FastGenerator": "motion_transition.inference.fast"}


def __getattr__(name):
    # Lazy, so that importing one stepper does not load every backend (and onnxruntime).
    if name in _PUBLIC:
        import importlib

        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
