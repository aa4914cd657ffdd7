"""The fast step exported and run outside eager PyTorch: ONNX (``torch.onnx.export``, run by
onnxruntime), TorchScript (script and per-batch trace) and ``torch.compile``. Each wraps a
:class:`~motion_transition.inference.stepper.FastStepper` and is called like it."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from motion_transition.inference.stepper import STEP_INPUTS, STEP_OUTPUTS, FastStepper, example_inputs
from motion_transition.util import atomic

Tensor = torch.Tensor


# --- ONNX --------------------------------------------------------------------------------------


class _NoNoiseStep(nn.Module):
    """The per-frame step without the optional noise input (for tracing and ONNX)."""

    def __init__(self, stepper: FastStepper):
        super().__init__()
        self.stepper = stepper

    def forward(self, hip_position, hip_rotation, rot6, lower_positions, hip_velocity, lower_velocity,
                target_hip_position, target_lower_positions, target_upper_rot6, dt, h, c):
        return self.stepper(hip_position, hip_rotation, rot6, lower_positions, hip_velocity, lower_velocity,
                            target_hip_position, target_lower_positions, target_upper_rot6, dt, h, c)



def keep_step_inputs(path, example) -> None:
    """Put back the step inputs an exporter dropped because the graph does not read them
    (``dt`` when the sampler has no ``z_dt``), unused, so that every step graph takes
    :data:`STEP_INPUTS` in order. ``example``: the export's example inputs (for the shapes)."""
    import onnx

    model = onnx.load(str(path))
    present = {i.name: i for i in model.graph.input}
    if list(present) == list(STEP_INPUTS):
        return
    inputs = [present.get(name) or onnx.helper.make_tensor_value_info(
        name, onnx.TensorProto.FLOAT, ["batch", *tuple(arg.shape[1:])]) for name, arg in zip(STEP_INPUTS, example)]
    del model.graph.input[:]
    model.graph.input.extend(inputs)
    onnx.save(model, str(path))


def export_onnx(stepper: FastStepper, path, opset: int = 17) -> str:
    """Export the per-frame step (inputs :data:`STEP_INPUTS`, outputs :data:`STEP_OUTPUTS`,
    batch axis dynamic) to ONNX with ``torch.onnx.export``, atomically. Returns the path.

    The LSTM cell is written out in elementary operations for the export (the fused ATen op
    has no ONNX form of its own); everything else is the stepper's graph.
    """
    import copy

    path = Path(path)
    exportable = copy.copy(stepper)
    exportable.lstm_op = False
    exportable.small_matmul = False
    module = _NoNoiseStep(exportable).eval()
    args = example_inputs(stepper, batch=2)
    dynamic = {name: {0: "batch"} for name in STEP_INPUTS + STEP_OUTPUTS}
    kwargs = dict(input_names=list(STEP_INPUTS), output_names=list(STEP_OUTPUTS), opset_version=opset,
                  do_constant_folding=True)
    try:
        import onnxscript  # noqa: F401  (the dynamo exporter needs it)
        have_onnxscript = True
    except ImportError:
        have_onnxscript = False

    def write(tmp):
        graph = Path(tmp + ".onnx")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                exported = False
                if have_onnxscript:
                    try:
                        torch.onnx.export(module, args, str(graph), dynamo=True, dynamic_axes=dynamic,
                                          external_data=False, **kwargs)
                        exported = True
                    except Exception:  # noqa: BLE001  - fall back to the TorchScript-based exporter
                        pass
                if not exported:
                    torch.onnx.export(module, args, str(graph), dynamo=False, dynamic_axes=dynamic, **kwargs)
            keep_step_inputs(graph, args)
            graph.replace(tmp)
        finally:
            graph.unlink(missing_ok=True)

    atomic.write_with(path, write)
    return str(path)


def onnx_session(path, threads: int = 1):
    """An onnxruntime CPU session of ``path`` with ``threads`` intra-op threads, operators run
    one after another, every graph optimisation on."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads)
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


class OnnxStepper:
    """The exported step run by onnxruntime; called like :class:`FastStepper` (without noise),
    on tensors or arrays, returning torch tensors (views of onnxruntime's NumPy outputs)."""

    def __init__(self, path, threads: int = 1):
        self.session = onnx_session(path, threads)
        self.input_names = [i.name for i in self.session.get_inputs()]
        self.output_names = [o.name for o in self.session.get_outputs()]
        self.threads = threads

    def run_numpy(self, *arrays):
        return self.session.run(self.output_names, dict(zip(self.input_names, arrays)))

    def __call__(self, *inputs, noise=None):
        if noise is not None:
            raise ValueError("the exported step has no noise input; use the PyTorch stepper for seeded transitions")
        arrays = [np.ascontiguousarray(x.numpy() if torch.is_tensor(x) else x, dtype=np.float32) for x in inputs]
        return tuple(torch.from_numpy(o) for o in self.run_numpy(*arrays))

    def observe(self, *inputs, noise=None):
        out = self(*inputs, noise=noise)
        return out[6], out[7]


def script_stepper(stepper: FastStepper):
    """``torch.jit.script`` of the stepper (forward and observe), or raise."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return torch.jit.script(stepper)


def trace_stepper(stepper: FastStepper, batch: int = 1, freeze: bool = True, optimize: bool = False):
    """``torch.jit.trace`` of the step without noise at one batch size (the FK loop and the
    Python branches unrolled), then ``torch.jit.freeze`` (weights inlined as constants; the
    numerics-changing folds off). ``optimize``: also ``torch.jit.optimize_for_inference``,
    which swaps kernels (oneDNN) and so changes results in the last bits — off by default."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(_NoNoiseStep(stepper).eval(), example_inputs(stepper, batch), check_trace=False)
        if freeze:
            traced = torch.jit.freeze(traced, optimize_numerics=False)
        if optimize:
            traced = torch.jit.optimize_for_inference(traced)
        return traced


class TracedStepper:
    """A stepper traced per batch size on first use (:func:`trace_stepper`); seeded noise and
    the context frames (``observe``) go through the untraced stepper."""

    def __init__(self, stepper: FastStepper, **trace_options):
        self.stepper = stepper
        self.options = trace_options
        self.traced = {}

    def __call__(self, *inputs, noise=None):
        if noise is not None:
            return self.stepper(*inputs, noise=noise)
        B = int(inputs[0].shape[0])
        if B not in self.traced:
            self.traced[B] = trace_stepper(self.stepper, B, **self.options)
        return self.traced[B](*inputs)

    def observe(self, *inputs, noise=None):
        return self.stepper.observe(*inputs, noise=noise)


def compile_stepper(stepper: FastStepper, **options):
    """``torch.compile`` of the stepper's forward (dynamic=False, fullgraph); compiles on first call."""
    return torch.compile(stepper, dynamic=False, fullgraph=True, **options)


