"""A fast per-frame inference path for a trained :class:`~motion_transition.models.model.TransitionSampler`.

The eager model (:class:`~motion_transition.inference.transition.TransitionGenerator`) spends most of a
batch-1 frame in Python: dataclasses, ``heading`` and ``to_character`` recomputed for the
sampler and again for the manifold, the sinusoid table rebuilt every frame, a clone and three
indexed writes to assemble the pose, FK with Python bookkeeping. :class:`FastStepper` does one
whole frame — sampler step, frozen manifold decoder, pose assembly and FK of every joint — on
plain tensors with precomputed index tensors, and repeats the eager model's floating-point
operations one for one (the same kernels at the same shapes; work is only merged where the
operation is exact element by element), so at the same batch size its frames equal the eager
ones bit for bit (as measured here) rather than to a tolerance that would drift over a long
transition.

API::

    from motion_transition.inference.fast import FastGenerator
    from motion_transition.inference.stepper import FastStepper
    from motion_transition.inference.export import OnnxStepper, export_onnx
    gen = FastGenerator.from_checkpoint("checkpoints/bandai-namco-2/sampler.pt", backend="auto")
    out = gen.generate(context, target, n_frames=30)      # = TransitionGenerator.generate_transition

    stepper = FastStepper(sampler)                        # nn.Module, one frame on tensors
    nxt = stepper(*state, *target_tensors, dt, h, c)      # -> 6 state tensors, h, c, positions (B, J, 3)
    export_onnx(stepper, "build/stepper.onnx")            # opset 17, dynamic batch axis
    ort = OnnxStepper("build/stepper.onnx", threads=1)    # same call, run by onnxruntime

A state is the six tensors of :class:`~motion_transition.models.model.CharacterState` in field order
(``hip_position (B, 3), hip_rotation (B, 3, 3), rot6 (B, J, 6), lower_positions (B, 6, 3),
hip_velocity (B, 3), lower_velocity (B, 6, 3)``); the target is three tensors from
:meth:`FastStepper.target_tensors` (``hip_position (B, 3), lower_positions (B, 6, 3),
upper_rot6 (B, 6|U|)``); ``dt (B,)`` is the number of frames to the target; ``h, c (B, H)`` the
LSTM state.

The weights are buffers that need no gradient, so no autograd graph is recorded; call the
stepper under ``torch.inference_mode()`` (as :meth:`FastGenerator.generate` does) to skip the
remaining version-counter bookkeeping.

Equality. At the same batch size the PyTorch paths (eager FastStepper, TorchScript script and
trace) give the eager model's frames bit for bit. onnxruntime computes its GEMMs, tanh, exp and
atan its own way: one frame agrees to about a unit in the last place, and over a free-running
transition the recurrent model lets such differences grow, as the eager model's own do between
two batch sizes (its batch-1 and batch-4 runs of the same request differ by up to ~3e-4 cm
after 100 frames at the paper's sizes, characters 500 cm from the origin). The ONNX graph
writes the 3x3/4x4 products out element-wise so that FK itself rounds exactly as PyTorch's.

Experts are blended the way the model was trained (``ManifoldConfig.blend``): by outputs
(all ``E`` experts evaluated, then mixed) or by weights (weights mixed, then one product).
The two are different functions, so the fast path never swaps one for the other. (At batch 1
blending by weights is not cheaper anyway: mixing the weights costs ``E·in·out``
multiply-adds, as many as evaluating every expert, plus the ``in·out`` of the product.)

:func:`~motion_transition.inference.cost.count_flops` counts the floating-point operations of one frame from the layer shapes.
"""


from __future__ import annotations

from typing import List, Optional, Tuple

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from motion_transition.data import rotations as rot
from motion_transition.data.skeleton import depth_levels
from motion_transition.models.model import (PLU, CharacterState, ExpertLayer, TransitionSampler, noise_mask,
                                            noise_schedule, require_implemented, require_manifold_path,
                                            time_embedding_table)

Tensor = torch.Tensor

STATE_FIELDS = ("hip_position", "hip_rotation", "rot6", "lower_positions", "hip_velocity", "lower_velocity")
TARGET_FIELDS = ("target_hip_position", "target_lower_positions", "target_upper_rot6")
STEP_INPUTS = STATE_FIELDS + TARGET_FIELDS + ("dt", "h", "c")
STEP_OUTPUTS = tuple("next_" + f for f in STATE_FIELDS) + ("next_h", "next_c", "positions")


# Every SamplerConfig and ManifoldConfig field, each read by FastStepper.__init__.
IMPLEMENTED_SAMPLER_FIELDS = frozenset({
    "encoder_hidden", "encoding_size", "lstm_size", "decoder_hidden", "z_scale", "time_embedding",
    "time_embedding_size", "time_embedding_clamp", "target_noise", "target_noise_std", "t_zero", "t_period",
    "noise_decay", "noise_on", "context_frames", "next_frame"})
IMPLEMENTED_MANIFOLD_FIELDS = frozenset({"latent_size", "hidden_size", "experts", "gate_hidden", "gate_input", "blend",
                                         "variational", "hip_condition", "body", "lower_body"})
# (the Table 1/2 variants hip_condition False, body "full" and lower_body "rotations" are refused)


# --- the operations of the eager model, on plain tensors -------------------------------------
# Each helper repeats the expression of the eager function it names, operation for operation.


def _plu(x: Tensor, alpha: float, c: float) -> Tensor:
    """model.PLU.forward."""
    return torch.maximum(alpha * (x + c) - c, torch.minimum(alpha * (x - c) + c, x))


def _yaw(cos: Tensor, sin: Tensor) -> Tensor:
    """rotations.yaw_matrix from the cosine and sine of the angle: (B,) -> (B, 3, 3)."""
    one, zero = torch.ones_like(cos), torch.zeros_like(cos)
    return torch.stack((cos, zero, sin, zero, one, zero, -sin, zero, cos), dim=-1).reshape(cos.shape + (3, 3))


def _sixd_to_matrix(r6: Tensor) -> Tensor:
    """rotations.sixd_to_matrix (Gram-Schmidt)."""
    a, b = r6[..., :3], r6[..., 3:]
    x = a / torch.linalg.norm(a, dim=-1, keepdim=True).clamp_min(1e-8)
    b = b - (x * b).sum(-1, keepdim=True) * x
    y = b / torch.linalg.norm(b, dim=-1, keepdim=True).clamp_min(1e-8)
    z = torch.cross(x, y, dim=-1)
    return torch.stack((x, y, z), dim=-1)


def _mm_small(a: Tensor, b: Tensor) -> Tensor:
    """``a @ b`` of small (..., n, k) @ (..., k, m) matrices as ``((a_i0 b_0j + a_i1 b_1j) + ...)``:
    the order of ATen's small-matrix bmm kernel (a plain loop, no fused multiply-add), so it
    equals ``torch.matmul`` bit for bit, and stays so in an ONNX graph, where a MatMul would
    be computed another way."""
    out = a[..., :, 0:1] * b[..., 0:1, :]
    for k in range(1, a.shape[-1]):
        out = out + a[..., :, k: k + 1] * b[..., k: k + 1, :]
    return out


def _matrix_to_sixd(m: Tensor) -> Tensor:
    return torch.cat((m[..., :, 0], m[..., :, 1]), dim=-1)


class FastStepper(nn.Module):
    """One frame of a trained sampler on plain tensors (see the module docstring for the
    inputs and outputs). Built from, and numerically equal to, ``sampler.step`` followed by
    ``state_positions``. The weights are copied (detached) into buffers.

    ``lstm_op``: use the fused ``torch.lstm_cell`` (one ATen op, the one ``nn.LSTMCell``
    calls) — ``False`` writes the cell out in elementary operations, which is what ONNX export
    needs; both orders of operations are ATen's.
    ``small_matmul``: the 3x3 and 4x4 products (FK, the yaw rotations) as ``torch.matmul``
    (one op each) — ``False`` writes them out element-wise in the same order
    (:func:`_mm_small`), bit-equal in PyTorch and reproduced exactly by onnxruntime (used for
    the ONNX export).

    FK composes 4x4 homogeneous transforms ``[[R, t], [0, 1]]``, one batched product per tree
    depth. In ATen's small-matrix kernel the translation column is then accumulated as
    ``((r0·o0 + r1·o1) + r2·o2) + t·1``, exactly the eager ``(R @ o) + t``, and the rotation
    block gets ``+ t·0`` added, which changes nothing but the sign of an exact zero.
    """

    def __init__(self, sampler: TransitionSampler, lstm_op: bool = True, small_matmul: bool = True):
        super().__init__()
        sampler = sampler.eval()
        cfg, man = sampler.cfg, sampler.manifold
        require_implemented(cfg, IMPLEMENTED_SAMPLER_FIELDS, "FastStepper")
        require_implemented(man.cfg, IMPLEMENTED_MANIFOLD_FIELDS, "FastStepper")
        require_manifold_path(cfg, "FastStepper", man.cfg)
        sk = sampler.skeleton
        self.skeleton = sk
        self.sampler_config = cfg
        self.manifold_config = man.cfg
        self.lstm_op = bool(lstm_op)
        self.small_matmul = bool(small_matmul)
        J = sk.num_joints
        self.num_joints = J
        self.n_upper = len(sk.upper)
        self.n_lower = len(sk.lower)
        self.n_pos = len(sk.lower_positional)
        self.latent_size = int(sampler.latent_size)
        self.lstm_size = int(cfg.lstm_size)
        self.encoding_size = int(cfg.encoding_size)
        self.z_scale = float(cfg.z_scale)
        self.blend_weights = man.cfg.blend == "weights"
        self.gate_full = man.cfg.gate_input == "full"
        self.experts = int(man.cfg.experts)

        def buf(name, t, dtype=torch.float32):
            self.register_buffer(name, torch.as_tensor(t).detach().to(dtype).clone().contiguous(), persistent=False)

        def idx(name, values):
            buf(name, torch.as_tensor(np.asarray(values, dtype=np.int64)), torch.int64)

        # joint groups
        idx("upper_idx", sk.upper)
        idx("lower_idx", sk.lower)
        # (hip, lower..., upper...) -> joint order
        assembly = [0] + list(sk.lower) + list(sk.upper)
        perm = np.empty(J, dtype=np.int64)
        perm[np.asarray(assembly)] = np.arange(J)
        idx("assembly_to_joint", perm)
        # heading: features.heading / skeleton.facing_direction
        left, right = sk.upper_legs
        d = torch.as_tensor(sk.offsets[left] - sk.offsets[right], dtype=torch.float32)
        buf("facing_d", d[:, None])
        # time-to-arrival embedding and scheduled target noise: the model module's pieces
        table = time_embedding_table(cfg)
        self.time_embedding = bool(cfg.time_embedding)
        self.time_clamp = table.clamp
        buf("time_denominator", table.denominator)
        self.n_cos = table.n_cos
        idx("time_gather", table.gather.numpy())
        self.target_noise, self.noise_decay, self.t_zero, self.t_period = noise_schedule(cfg)
        buf("noise_mask", noise_mask(cfg)[None, :, None].expand(1, 3, cfg.encoding_size))
        buf("origin_mask", torch.tensor([1.0, 0.0, 1.0]))

        # sampler normalisation (state, target, offset stacked along a leading axis of 3)
        buf("enc_mean", torch.stack((sampler.state_norm.mean, sampler.target_norm.mean, sampler.offset_norm.mean)))
        buf("enc_std", torch.stack((sampler.state_norm.std, sampler.target_norm.std, sampler.offset_norm.std)))
        buf("lpn_mean", sampler.lower_position_norm.mean)
        buf("lpn_std", sampler.lower_position_norm.std)
        buf("out_mean", sampler.out_norm.mean)
        buf("out_std", sampler.out_norm.std)
        # encoders: Linear, PLU, Linear, PLU each
        encoders = (sampler.state_encoder, sampler.target_encoder, sampler.offset_encoder)
        plus = [m for e in encoders for m in e if isinstance(m, PLU)]
        self.plu_alpha, self.plu_c = float(plus[0].alpha), float(plus[0].c)
        if any((p.alpha, p.c) != (self.plu_alpha, self.plu_c) for p in plus):
            raise ValueError("FastStepper assumes one PLU (alpha, c) for all encoders")
        for n, e in zip(("se", "te", "oe"), encoders):
            buf(f"{n}1_w", e[0].weight)
            buf(f"{n}1_b", e[0].bias)
            buf(f"{n}2_w", e[2].weight)
            buf(f"{n}2_b", e[2].bias)
        # LSTM
        buf("w_ih", sampler.lstm.weight_ih)
        buf("w_hh", sampler.lstm.weight_hh)
        buf("b_ih", sampler.lstm.bias_ih)
        buf("b_hh", sampler.lstm.bias_hh)
        # decoder MLP (Linear, ELU)* and head
        dec = [m for m in sampler.decoder if isinstance(m, nn.Linear)]
        if len(dec) != 2:
            raise ValueError("FastStepper expects two decoder layers (decoder_hidden of length 2)")
        buf("d1_w", dec[0].weight)
        buf("d1_b", dec[0].bias)
        buf("d2_w", dec[1].weight)
        buf("d2_b", dec[1].bias)
        buf("head_w", sampler.head.weight)
        buf("head_b", sampler.head.bias)
        # manifold
        buf("cond_mean", man.cond_norm.mean)
        buf("cond_std", man.cond_norm.std)
        buf("hv_mean", man.hip_velocity_norm.mean)
        buf("hv_std", man.hip_velocity_norm.std)
        buf("mout_mean", man.out_norm.mean)
        buf("mout_std", man.out_norm.std)
        gate = [m for m in man.decoder.gate if isinstance(m, nn.Linear)]
        buf("g1_w", gate[0].weight)
        buf("g1_b", gate[0].bias)
        buf("g2_w", gate[1].weight)
        buf("g2_b", gate[1].bias)
        buf("g3_w", gate[2].weight)
        buf("g3_b", gate[2].bias)
        layers: List[ExpertLayer] = list(man.decoder.layers)
        E = self.experts
        for k_, layer in enumerate(layers):
            w = layer.weight.detach()                      # (E, in, out)
            buf(f"x{k_}_w", w)
            buf(f"x{k_}_b", layer.bias)
            # (in, E*out), the layout of the eager einsum "bi,eio->beo" for the first layer
            buf(f"x{k_}_wflat", w.permute(1, 0, 2).reshape(w.shape[1], E * w.shape[2]))
            # (E, in*out), the layout of the weight-blending einsum "be,eio->bio"
            buf(f"x{k_}_wblend", w.reshape(E, -1))
        self.expert_in = [int(l.weight.shape[1]) for l in layers]
        self.expert_out = [int(l.weight.shape[2]) for l in layers]
        # FK by depth levels, as skeleton.forward_kinematics; joints are kept in level order
        # (root, then depth 1, depth 2, ...), the order of its slots
        offsets = torch.as_tensor(sk.offsets, dtype=torch.float32)
        index = {0: 0}
        order = [0]
        self.level_slots, self.level_bounds = [], []
        for level in depth_levels(sk.parents):
            self.level_slots.append(torch.as_tensor([index[int(sk.parents[j])] for j in level], dtype=torch.int64))
            self.level_bounds.append([len(order), len(order) + len(level)])
            for j in level:
                index[int(j)] = len(order)
                order.append(int(j))
        idx("level_to_joint", [index[j] for j in range(J)])
        # (hip, lower..., upper...) -> level order
        assembly_pos = {j: a for a, j in enumerate(assembly)}
        idx("assembly_to_level", [assembly_pos[j] for j in order])
        buf("fk_offsets", offsets[torch.as_tensor(order[1:])])
        buf("fk_bottom", torch.tensor([[0.0, 0.0, 0.0, 1.0]]))

    # --- pieces ---

    def _lstm(self, x: Tensor, h: Tensor, c: Tensor) -> Tuple[Tensor, Tensor]:
        if self.lstm_op:
            return torch.lstm_cell(x, (h, c), self.w_ih, self.w_hh, self.b_ih, self.b_hh)
        # ATen's LSTMCell: gates = linear_hh(h) + linear_ih(x); cy = f*c + i*g; hy = o*tanh(cy)
        gates = F.linear(h, self.w_hh, self.b_hh) + F.linear(x, self.w_ih, self.b_ih)
        i, f, g, o = gates.chunk(4, 1)
        i, f, g, o = torch.sigmoid(i), torch.sigmoid(f), torch.tanh(g), torch.sigmoid(o)
        cy = f * c + i * g
        return o * torch.tanh(cy), cy

    def _time_embedding(self, dt: Tensor) -> Tensor:
        if self.time_clamp > 0:
            dt = dt.clamp(max=self.time_clamp)
        angle = dt[:, None] / self.time_denominator
        table = torch.cat((torch.sin(angle), torch.cos(angle[:, : self.n_cos]), torch.zeros_like(angle[:, :1])), -1)
        return table.index_select(1, self.time_gather)

    def _encode(self, hip_position: Tensor, hip_rotation: Tensor, rot6: Tensor, lower_positions: Tensor,
                hip_velocity: Tensor, lower_velocity: Tensor, target_hip_position: Tensor,
                target_lower_positions: Tensor, target_upper_rot6: Tensor, dt: Tensor, h: Tensor, c: Tensor,
                noise: Optional[Tensor]):
        """Encoders and LSTM; also the quantities in character axes the decoder reuses."""
        B = hip_position.shape[0]
        # heading psi (features.heading)
        lateral = (hip_rotation @ self.facing_d)[..., 0]
        forward = torch.stack((-lateral[..., 2], torch.zeros_like(lateral[..., 0]), lateral[..., 0]), dim=-1)
        forward = forward / torch.linalg.norm(forward, dim=-1, keepdim=True).clamp_min(1e-8)
        psi = torch.atan2(forward[..., 0], forward[..., 2])
        # separate calls, as in the eager model: a transcendental's vectorised and scalar
        # paths may differ in the last bit, so elements must keep their positions
        neg = -psi
        cos_all = torch.stack((torch.cos(psi), torch.cos(neg)))
        sin_all = torch.stack((torch.sin(psi), torch.sin(neg)))
        cos, sin = cos_all[0], sin_all[0]
        # every world vector the sampler and the manifold read, into character axes at once
        origin = hip_position * self.origin_mask
        vec = torch.cat((hip_velocity[:, None], lower_velocity, (target_hip_position - origin)[:, None],
                         (hip_position - origin)[:, None], target_lower_positions, lower_positions), 1)
        cc, ss = cos[:, None], sin[:, None]
        x, y, z = vec.unbind(-1)
        vc = torch.stack((cc * x - ss * z, y, ss * x + cc * z), dim=-1)
        n = self.n_pos
        v_h = vc[:, 0]
        v_l = vc[:, 1: 1 + n].flatten(1)
        p_h_t = vc[:, 1 + n]
        p_h_i = vc[:, 2 + n]
        p_l = ((vc[:, 3 + n: 3 + 3 * n].reshape(B, 2, 3 * n)) - self.lpn_mean) / self.lpn_std
        p_l_t_raw = vc[:, 3 + n: 3 + 2 * n].flatten(1)
        r_u = rot6.index_select(1, self.upper_idx).flatten(1)
        state_in = torch.cat((v_h, v_l, r_u), -1)
        target_in = torch.cat((p_h_t, p_l_t_raw, target_upper_rot6), -1)
        offset_in = torch.cat((p_h_t - p_h_i, p_l[:, 0] - p_l[:, 1], target_upper_rot6 - r_u), -1)
        enc = (torch.stack((state_in, target_in, offset_in)) - self.enc_mean[:, None]) / self.enc_std[:, None]
        a, pc = self.plu_alpha, self.plu_c
        # Each product reads a fresh (allocator-aligned) tensor, as in the eager model: on some
        # CPUs (seen on an AMD EPYC with AVX2, not on an AVX-512 Xeon) the GEMM kernel rounds
        # differently when its input starts at an unaligned address inside a larger tensor.
        h1 = torch.cat((F.linear(enc[0].clone(), self.se1_w, self.se1_b), F.linear(enc[1].clone(), self.te1_w, self.te1_b),
                        F.linear(enc[2].clone(), self.oe1_w, self.oe1_b)), -1)
        h1 = _plu(h1, a, pc).reshape(B, 3, -1)
        h2 = torch.cat((F.linear(h1[:, 0].contiguous(), self.se2_w, self.se2_b), F.linear(h1[:, 1].contiguous(), self.te2_w, self.te2_b),
                        F.linear(h1[:, 2].contiguous(), self.oe2_w, self.oe2_b)), -1)
        h2 = _plu(h2, a, pc)
        if self.time_embedding:
            h2 = (h2.reshape(B, 3, -1) + self._time_embedding(dt)[:, None]).reshape(B, -1)
        if noise is not None and self.target_noise:
            if self.noise_decay:
                scale = ((dt - self.t_zero) / (self.t_period - self.t_zero)).clamp(0.0, 1.0)
            else:
                scale = torch.ones_like(dt)
            # noise (B, 2, e) on (target, offset); the state encoding gets + 0 (exact)
            full = torch.cat((torch.zeros_like(noise[:, :1]), noise), 1) * self.noise_mask
            h2 = (h2.reshape(B, 3, -1) + scale[:, None, None] * full).reshape(B, -1)
        h, c = self._lstm(h2, h, c)
        return h, c, cos_all, sin_all, v_h, v_l, r_u

    def _experts(self, gi: Tensor, extra: Tensor, gate: Tensor) -> Tensor:
        """model.MixtureDecoder's experts for the configured blend."""
        B = gi.shape[0]
        E = self.experts
        if self.blend_weights:
            ins, outs = self.expert_in, self.expert_out
            w = (gate @ self.x0_wblend).reshape(B, ins[0], outs[0])
            x = F.elu(torch.bmm(gi[:, None], w)[:, 0] + gate @ self.x0_b)
            w = (gate @ self.x1_wblend).reshape(B, ins[1], outs[1])
            x = F.elu(torch.bmm(torch.cat((x, extra), -1)[:, None], w)[:, 0] + gate @ self.x1_b)
            w = (gate @ self.x2_wblend).reshape(B, ins[2], outs[2])
            return torch.bmm(torch.cat((x, extra), -1)[:, None], w)[:, 0] + gate @ self.x2_b
        x = (gi @ self.x0_wflat).reshape(B, E, self.expert_out[0]) + self.x0_b
        extra_e = extra[:, None].expand(-1, E, -1)
        x = torch.bmm(torch.cat((F.elu(x), extra_e), -1).transpose(0, 1), self.x1_w).transpose(0, 1) + self.x1_b
        x = torch.bmm(torch.cat((F.elu(x), extra_e), -1).transpose(0, 1), self.x2_w).transpose(0, 1) + self.x2_b
        return (gate[..., None] * x).sum(1)

    # --- one frame ---

    @torch.jit.export
    def observe(self, hip_position: Tensor, hip_rotation: Tensor, rot6: Tensor, lower_positions: Tensor,
                hip_velocity: Tensor, lower_velocity: Tensor, target_hip_position: Tensor,
                target_lower_positions: Tensor, target_upper_rot6: Tensor, dt: Tensor, h: Tensor, c: Tensor,
                noise: Optional[Tensor] = None) -> Tuple[Tensor, Tensor]:
        """A context frame: the LSTM reads the state; returns the new (h, c) only."""
        h, c, _, _, _, _, _ = self._encode(hip_position, hip_rotation, rot6, lower_positions, hip_velocity,
                                           lower_velocity, target_hip_position, target_lower_positions,
                                           target_upper_rot6, dt, h, c, noise)
        return h, c

    def forward(self, hip_position: Tensor, hip_rotation: Tensor, rot6: Tensor, lower_positions: Tensor,
                hip_velocity: Tensor, lower_velocity: Tensor, target_hip_position: Tensor,
                target_lower_positions: Tensor, target_upper_rot6: Tensor, dt: Tensor, h: Tensor, c: Tensor,
                noise: Optional[Tensor] = None):
        B = hip_position.shape[0]
        L, U = self.latent_size, self.n_upper
        h, c, cos_all, sin_all, v_h, v_l, r_u = self._encode(
            hip_position, hip_rotation, rot6, lower_positions, hip_velocity, lower_velocity, target_hip_position,
            target_lower_positions, target_upper_rot6, dt, h, c, noise)
        # sampler decoder and head
        out = F.linear(F.elu(F.linear(F.elu(F.linear(h, self.d1_w, self.d1_b)), self.d2_w, self.d2_b)),
                       self.head_w, self.head_b)
        z = torch.tanh(out[:, :L]) * self.z_scale
        rest = out[:, L:] * self.out_std + self.out_mean
        hip_velocity_c = rest[:, :3]
        upper_delta = rest[:, 3: 3 + 6 * U]
        hip_rot_delta = rest[:, 3 + 6 * U:]
        # the hip rotation in character axes (rotation_to_character: yaw(-psi) @ R)
        yaws = _yaw(cos_all, sin_all)                      # (2, B, 3, 3): yaw(psi), yaw(-psi)
        r_h = _matrix_to_sixd(self._mm(yaws[1], hip_rotation))
        hip_rot6_c = r_h + hip_rot_delta
        upper = r_u + upper_delta
        # manifold decoder (MotionManifold.decode)
        r_l_cur = rot6.index_select(1, self.lower_idx)
        cond = torch.cat((v_h, v_l, r_h, r_l_cur.flatten(1)), -1)
        cond_n = (cond - self.cond_mean) / self.cond_std
        extra = torch.cat((z, (hip_velocity_c - self.hv_mean) / self.hv_std), -1)
        gi = torch.cat((cond_n, extra), -1)
        g_in = gi if self.gate_full else cond_n
        gate = torch.softmax(F.linear(F.elu(F.linear(F.elu(F.linear(g_in, self.g1_w, self.g1_b)), self.g2_w, self.g2_b)),
                                      self.g3_w, self.g3_b), dim=-1)
        mout = self._experts(gi, extra, gate) * self.mout_std + self.mout_mean
        v_l_next_c = mout[:, : 3 * self.n_pos].reshape(B, self.n_pos, 3)
        r_l_next = r_l_cur + mout[:, 3 * self.n_pos:].reshape(B, self.n_lower, 6)
        # advance: from character axes to the world
        vel = torch.cat((hip_velocity_c[:, None], v_l_next_c), 1)
        cc, ss = cos_all[0][:, None], sin_all[0][:, None]
        x, y, zz = vel.unbind(-1)
        vel = torch.stack((cc * x + ss * zz, y, -ss * x + cc * zz), dim=-1)
        hip_velocity_next = vel[:, 0]
        lower_velocity_next = vel[:, 1:]
        # local rotation matrices of (hip in character axes, lower, upper)
        six = torch.cat((hip_rot6_c[:, None], r_l_next, upper.reshape(B, U, 6)), 1)
        mats = _sixd_to_matrix(six)
        hip_rotation_next = self._mm(yaws[0], mats[:, 0])
        rot6_next = torch.cat((_matrix_to_sixd(hip_rotation_next)[:, None], six[:, 1:]), 1).index_select(
            1, self.assembly_to_joint)
        local = torch.cat((hip_rotation_next[:, None], mats[:, 1:]), 1).index_select(1, self.assembly_to_level)
        hip_position_next = hip_position + hip_velocity_next
        positions = self._fk(local, hip_position_next)
        return (hip_position_next, hip_rotation_next, rot6_next, lower_positions + lower_velocity_next,
                hip_velocity_next, lower_velocity_next, h, c, positions)

    def _mm(self, a: Tensor, b: Tensor) -> Tensor:
        return a @ b if self.small_matmul else _mm_small(a, b)

    def _fk(self, local: Tensor, root: Tensor) -> Tensor:
        """skeleton.forward_kinematics (positions only): ``local`` (B, J, 3, 3) in level order,
        the root position (B, 3) -> global positions (B, J, 3) in joint order."""
        B, J = local.shape[0], local.shape[1]
        translation = torch.cat((root[:, None], self.fk_offsets.expand(B, J - 1, 3)), 1)[..., None]
        transform = torch.cat((torch.cat((local, translation), -1), self.fk_bottom.expand(B, J, 1, 4)), -2)
        stack = transform[:, :1]
        for slots, bounds in zip(self.level_slots, self.level_bounds):
            stack = torch.cat((stack, self._mm(stack.index_select(1, slots), transform[:, bounds[0]: bounds[1]])), 1)
        return stack[:, :, :3, 3].index_select(1, self.level_to_joint)

    # --- conversions (not part of the scripted/exported graph) ---

    @torch.jit.ignore
    def target_tensors(self, target: CharacterState) -> Tuple[Tensor, Tensor, Tensor]:
        """The three target inputs of a target state (constant over a transition)."""
        upper = torch.as_tensor(self.skeleton.upper)
        return (target.hip_position.contiguous(), target.lower_positions.contiguous(),
                target.rot6[:, upper].flatten(1).contiguous())

    def _apply(self, fn, recurse=True):
        # the FK index and offset lists are plain attributes: move them with the buffers
        super()._apply(fn, recurse)
        self.level_slots = [fn(t) for t in self.level_slots]
        return self


def state_tensors(state: CharacterState) -> Tuple[Tensor, ...]:
    return tuple(getattr(state, f).contiguous() for f in STATE_FIELDS)


def example_inputs(stepper: FastStepper, batch: int = 1, seed: int = 0) -> Tuple[Tensor, ...]:
    """Plausible random step inputs (valid rotations, hip about 90 cm up) of a batch."""
    g = torch.Generator().manual_seed(seed)
    J, n, H = stepper.num_joints, stepper.n_pos, stepper.lstm_size
    q = rot.quat_normalize(torch.randn(batch, J, 4, generator=g) * 0.2 + torch.tensor([1.0, 0, 0, 0]))
    m = rot.quat_to_matrix(q)
    hip_pos = torch.randn(batch, 3, generator=g) * 5 + torch.tensor([0.0, 90.0, 0.0])
    lower = torch.randn(batch, n, 3, generator=g) * 20
    r6 = rot.matrix_to_sixd(m)
    return (hip_pos, m[:, 0].contiguous(), r6, lower, torch.randn(batch, 3, generator=g), torch.randn(batch, n, 3, generator=g),
            hip_pos + torch.randn(batch, 3, generator=g) * 50, lower + torch.randn(batch, n, 3, generator=g),
            r6[:, torch.as_tensor(stepper.skeleton.upper)].flatten(1).contiguous(),
            torch.full((batch,), 20.0), torch.zeros(batch, H), torch.zeros(batch, H))

