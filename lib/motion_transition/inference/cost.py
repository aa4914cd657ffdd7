"""What one frame of the sampler costs, counted from the layer shapes: floating-point
operations (:func:`count_flops`), the GEMM shapes (:func:`gemm_shapes`) and the bytes of the
weights (:func:`weight_bytes`; of an exported graph, :func:`graph_weight_bytes`). Used by the
inference benchmark and the latency records of the real-time path."""

from __future__ import annotations

import torch.nn as nn

from motion_transition.models.model import ExpertLayer, TransitionSampler


def linear_flops(size_in: int, size_out: int, batch: int = 1) -> int:
    """``2·in·out`` per sample (multiply and add; bias adds not counted)."""
    return 2 * size_in * size_out * batch


def lstm_cell_flops(size_in: int, hidden: int, batch: int = 1) -> int:
    """The four gates: ``2·4·H·(in + H)`` per sample (the element-wise gate maths not counted)."""
    return 2 * 4 * hidden * (size_in + hidden) * batch


def expert_flops(experts: int, size_in: int, size_out: int, blend: str = "outputs", batch: int = 1) -> int:
    """One expert layer: by outputs all ``E`` experts, ``2·E·in·out``; by weights the blend of
    the weights ``2·E·in·out`` plus the one product ``2·in·out``."""
    if blend == "weights":
        return (2 * experts * size_in * size_out + 2 * size_in * size_out) * batch
    return 2 * experts * size_in * size_out * batch


def module_flops(module: nn.Module, batch: int = 1, blend: str = "outputs") -> int:
    """Matrix-product FLOPs of the Linear, LSTMCell and ExpertLayer modules inside ``module``."""
    total = 0
    for m in module.modules():
        if isinstance(m, nn.Linear):
            total += linear_flops(m.in_features, m.out_features, batch)
        elif isinstance(m, nn.LSTMCell):
            total += lstm_cell_flops(m.input_size, m.hidden_size, batch)
        elif isinstance(m, ExpertLayer):
            E, i, o = m.weight.shape
            total += expert_flops(E, i, o, blend, batch)
    return total


def fk_flops(num_joints: int, batch: int = 1) -> int:
    """FK of the non-root joints: a 3x3 @ 3x3 (2·27) and a 3x3 @ 3x1 (2·9) per joint."""
    return (num_joints - 1) * (2 * 27 + 2 * 9) * batch


def count_flops(sampler: TransitionSampler, batch: int = 1) -> dict:
    """FLOPs of one frame by component (matrix products only; element-wise work — norms,
    activations, the Gram-Schmidt of the 6-D rotations — is not counted), plus ``total``."""
    man = sampler.manifold
    blend = man.cfg.blend
    out = {
        "state_encoder": module_flops(sampler.state_encoder, batch),
        "target_encoder": module_flops(sampler.target_encoder, batch),
        "offset_encoder": module_flops(sampler.offset_encoder, batch),
        "lstm": module_flops(sampler.lstm, batch),
        "decoder": module_flops(sampler.decoder, batch),
        "head": module_flops(sampler.head, batch),
        "manifold_gate": module_flops(man.decoder.gate, batch),
        "manifold_experts": sum(module_flops(l, batch, blend) for l in man.decoder.layers),
        # heading (3x3 @ 3x1), rotation to and from character axes (two 3x3 @ 3x3)
        "pose_rotations": (2 * 9 + 2 * 2 * 27) * batch,
        "fk": fk_flops(sampler.skeleton.num_joints, batch),
    }
    out["total"] = sum(out.values())
    return out


def gemm_shapes(sampler: TransitionSampler) -> list:
    """The (in, out, count) of the model's dense products per frame, largest first; expert
    layers by outputs appear as ``(in, E·out)``; the LSTM as its two products."""
    shapes = {}

    def add(i, o, n=1):
        shapes[(i, o)] = shapes.get((i, o), 0) + n

    for m in sampler.modules():
        if isinstance(m, nn.Linear):
            add(m.in_features, m.out_features)
        elif isinstance(m, nn.LSTMCell):
            add(m.input_size, 4 * m.hidden_size)
            add(m.hidden_size, 4 * m.hidden_size)
        elif isinstance(m, ExpertLayer):
            E, i, o = m.weight.shape
            add(i, E * o)
    # the manifold's encoder is not used at inference
    for m in sampler.manifold.encoder.modules():
        if isinstance(m, nn.Linear):
            shapes[(m.in_features, m.out_features)] -= 1
    return sorted(((i, o, n) for (i, o), n in shapes.items() if n > 0), key=lambda s: -s[0] * s[1])


def weight_bytes(sampler: TransitionSampler) -> dict:
    """Bytes of weights read per frame (float32), by component; the manifold encoder excluded."""
    def size(m):
        return sum(p.numel() * p.element_size() for p in m.parameters())

    man = sampler.manifold
    out = {"lstm": size(sampler.lstm),
           "encoders": size(sampler.state_encoder) + size(sampler.target_encoder) + size(sampler.offset_encoder),
           "decoder_head": size(sampler.decoder) + size(sampler.head),
           "manifold_decoder": size(man.decoder)}
    out["total"] = sum(out.values())
    return out


def graph_weight_bytes(onnx_path) -> dict:
    """Bytes of an ONNX graph's initializers and constants (what a frame of the exported step
    reads besides its activations), by element type, and their ``total``."""
    import onnx
    from onnx import numpy_helper

    model = onnx.load(str(onnx_path))
    tensors = list(model.graph.initializer)
    tensors += [a.t for n in model.graph.node if n.op_type == "Constant" for a in n.attribute if a.name == "value"]
    out = {}
    for tensor in tensors:
        array = numpy_helper.to_array(tensor)
        out[str(array.dtype)] = out.get(str(array.dtype), 0) + array.nbytes
    out["total"] = sum(out.values())
    return out
