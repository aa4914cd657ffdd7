"""A compact per-frame graph for real-time use, its int8 form for onnxruntime, and a loop on
bound buffers.

:class:`~motion_transition.inference.fast.FastStepper` repeats the eager model's operations
one for one, so its frames equal the eager ones bit for bit; that costs a graph of ~420
operators after onnxruntime's own fusions, and 37.6 MB of float32 weights streamed from memory
every frame at the paper's sizes. At batch 1 on a CPU those two costs are the whole frame.
:class:`CompactStepper` computes the same function with fewer operations:

* every z-scoring of an output is folded into the weights of the layer that produces it (the
  head's, and the manifold's in its last expert layer: exact because the gate weights sum to
  one), and the offset encoder's input z-scoring into its first layer; the inputs themselves
  are z-scored explicitly, one vector at a time, because int8 products need inputs of one
  scale (below);
* the heading's cosine and sine come from the normalised forward vector, not via ``atan2``;
  every vector is rotated to and from character axes by one batched 3x3 product;
* the LSTM's two products use gate rows reordered to (i, f, o, g), so the three sigmoids are
  one operation, and both biases are one; the expert layers keep the experts on a leading
  axis throughout, and the part of their input shared by all experts (``z``, ``v_h``) is one
  2-D product for both layers and all experts;
* no shape arithmetic on the batch size, so the exported graph carries none;
* FK composes 4x4 transforms, one batched product per tree depth.

It equals the eager model to float32 rounding, not bit for bit (a reordered sum rounds
differently); ``tests/test_realtime.py`` bounds the difference.

:func:`export_compact_onnx` writes it to ONNX with its weights as initializers; with
``weights="int8"`` it applies onnxruntime's dynamic quantization
(``onnxruntime.quantization.quantize_dynamic``: int8 weights with one scale per output
channel, activations quantized per call) to the large products, by default all but the ones
that read input features (:data:`FEATURE_PRODUCTS`). That is a different, approximate model:
notebook 03 scores it on the test split like the model (``benchmark_method(...,
backend="compact-int8")``, or ``--methods model:compact-int8`` on the benchmark command line),
and ``benchmarks/bench_inference.py`` times it.

:class:`BoundLoop` runs any exported step frame after frame on buffers bound once (the loop a
game runs). Inputs and outputs are those of
:class:`~motion_transition.inference.fast.FastStepper` (see its module docstring) without
the noise: the compact graph is for evaluation-mode inference, where the paper adds no target
noise.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path
from typing import Tuple

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from motion_transition.data.skeleton import depth_levels
from motion_transition.inference.export import keep_step_inputs, onnx_session
from motion_transition.inference.stepper import STEP_INPUTS, STEP_OUTPUTS, example_inputs
from motion_transition.models.model import (PLU, TransitionSampler, require_implemented, require_manifold_path,
                                            time_embedding_table)
from motion_transition.util import atomic

Tensor = torch.Tensor

WEIGHT_FORMATS = ("float32", "int8")
# The products that read the networks' input features (z-scored, but heterogeneous: a few
# elements far out in the tails widen the one activation scale an int8 product takes per call)
# stay float32 in the int8 graph by default: quantizing them too raised the foot skate on the
# Bandai-Namco-2 test split by up to 20 %, the rest changes the metrics by < 0.3 % (README,
# "Inference speed and the real-time path"; notebook 03).
FEATURE_PRODUCTS = ("enc1", "gate1", "exp0", "exp_shared")
# Products with fewer weights than this stay float32 in the int8 graph: quantizing them saves
# a few kB of traffic but adds two operators (quantize, rescale) each.
MIN_QUANTIZED_WEIGHTS = 16_384


# The fields CompactStepper reads, and those of the scheduled target noise, which evaluation-mode
# inference does not add (the step has no noise input; seeded transitions need FastStepper).
IMPLEMENTED_SAMPLER_FIELDS = frozenset({
    "encoder_hidden", "encoding_size", "lstm_size", "decoder_hidden", "z_scale", "time_embedding",
    "time_embedding_size", "time_embedding_clamp", "context_frames",
    "target_noise", "target_noise_std", "t_zero", "t_period", "noise_decay", "noise_on", "next_frame"})
IMPLEMENTED_MANIFOLD_FIELDS = frozenset({"latent_size", "hidden_size", "experts", "gate_hidden", "gate_input", "blend",
                                         "variational", "hip_condition", "body", "lower_body"})
# (the Table 1/2 variants hip_condition False, body "full" and lower_body "rotations" are refused)


def _affine(x: Tensor, weight: Tensor, bias: Tensor | None = None) -> Tensor:
    """``x @ weight + bias`` with ``weight`` stored (in, out): exported as MatMul (+ Add), the
    form onnxruntime's quantizer and its MatMul+Add fusion take."""
    y = x @ weight
    return y if bias is None else y + bias


def _f32(x) -> Tensor:
    return torch.as_tensor(x, dtype=torch.float64).to(torch.float32).contiguous()


class CompactStepper(nn.Module):
    """One evaluation-mode frame of a trained sampler as a compact graph (module docstring).
    ``forward`` takes and returns what ``FastStepper.forward`` does (without ``noise``);
    ``observe`` returns only the new LSTM state. All folds are computed in float64."""

    def __init__(self, sampler: TransitionSampler):
        super().__init__()
        sampler = sampler.eval()
        cfg, man, sk = sampler.cfg, sampler.manifold, sampler.skeleton
        require_implemented(cfg, IMPLEMENTED_SAMPLER_FIELDS, "CompactStepper")
        require_implemented(man.cfg, IMPLEMENTED_MANIFOLD_FIELDS, "CompactStepper")
        require_manifold_path(cfg, "CompactStepper", man.cfg)
        self.skeleton = sk
        J, U = sk.num_joints, len(sk.upper)
        n, n_lower = len(sk.lower_positional), len(sk.lower)
        L, H = int(sampler.latent_size), int(cfg.lstm_size)
        E = int(man.cfg.experts)
        self.num_joints, self.n_upper, self.n_pos, self.n_lower = J, U, n, n_lower
        self.latent_size, self.lstm_size, self.experts = L, H, E
        self.encoding_size = int(cfg.encoding_size)
        self.encoder_hidden = int(cfg.encoder_hidden)
        self.z_scale = float(cfg.z_scale)
        if man.cfg.blend != "outputs":
            raise ValueError("CompactStepper supports manifolds that blend experts by outputs (ManifoldConfig.blend)")
        if len([m for m in sampler.decoder if isinstance(m, nn.Linear)]) != 2:
            raise ValueError("CompactStepper expects two decoder layers (decoder_hidden of length 2)")

        def param(name, value, dtype=torch.float32):
            # parameters (no gradient), so that ONNX export writes them as named initializers
            self.register_parameter(name, nn.Parameter(torch.as_tensor(value).to(dtype).contiguous(), requires_grad=False))

        def index(name, values):
            self.register_buffer(name, torch.as_tensor(np.asarray(values, dtype=np.int64)), persistent=False)

        d = lambda t: t.detach().to(torch.float64)   # noqa: E731

        # heading: the hip-line direction of the upper legs (features.heading)
        left, right = sk.upper_legs
        param("facing_d", torch.as_tensor(sk.offsets[left] - sk.offsets[right], dtype=torch.float32)[:, None])
        index("upper_idx", sk.upper)
        index("lower_idx", sk.lower)

        # --- encoders. Their inputs come from u = (state: v_h, v_l, r_u | target: p_h_t,
        # p_l_t, r_u_t | current: p_h_i, p_l_i, r_u), z-scored before any product, the state
        # block with the state statistics and the other two with the target's: raw, its
        # elements differ in scale by 100x (cm against rotation-matrix entries), which an int8
        # product's one activation scale per call could not hold. Then the state and target
        # encoders read their blocks as they are, and the offset encoder the difference of
        # the last two, its own z-scoring (and the leg positions' one) folded into its weights.
        block = 3 + 3 * n + 6 * U
        self.block_size = block
        norms = {"state": sampler.state_norm, "target": sampler.target_norm, "offset": sampler.offset_norm}
        encoders = {"state": sampler.state_encoder, "target": sampler.target_encoder, "offset": sampler.offset_encoder}
        sm, ss = d(norms["state"].mean), d(norms["state"].std)
        tm, ts = d(norms["target"].mean), d(norms["target"].std)
        param("u_mean", _f32(torch.cat((sm, tm, tm))))
        param("u_inv_std", _f32(1.0 / torch.cat((ss, ts, ts))))
        # offset_in = leg_scale * (target - current) = leg_scale * ts * (t_n - c_n)
        leg_scale = torch.ones(block, dtype=torch.float64)
        leg_scale[3: 3 + 3 * n] = 1.0 / d(sampler.lower_position_norm.std)
        om, os_ = d(norms["offset"].mean), d(norms["offset"].std)
        for i, k in enumerate(("state", "target", "offset")):
            w, b = d(encoders[k][0].weight), d(encoders[k][0].bias)
            if k == "offset":
                b = b - w @ (om / os_)
                w = w * (leg_scale * ts / os_)[None, :]
            param(f"enc1_w{i}", _f32(w.t()))
            param(f"enc1_b{i}", _f32(b))
        for i, k in enumerate(("state", "target", "offset")):
            param(f"enc2_w{i}", _f32(d(encoders[k][2].weight).t()))
            param(f"enc2_b{i}", _f32(d(encoders[k][2].bias)))
        plus = [m for e in encoders.values() for m in e if isinstance(m, PLU)]
        if any((p.alpha, p.c) != (plus[0].alpha, plus[0].c) for p in plus):
            raise ValueError("CompactStepper assumes one PLU (alpha, c) for all encoders")
        self.plu_alpha = float(plus[0].alpha)
        self.plu_shift = float(plus[0].alpha * plus[0].c - plus[0].c)   # alpha(x+c)-c = alpha x + shift

        # time-to-arrival embedding (the model module's table), one slot row for all three encodings
        table = time_embedding_table(cfg)
        self.time_embedding = bool(cfg.time_embedding)
        self.time_clamp = table.clamp
        self.register_buffer("time_denominator", table.denominator, persistent=False)
        self.n_cos = table.n_cos
        self.time_padding = table.padded
        index("time_gather", np.tile(table.gather.numpy(), 3))

        # LSTM, gate rows (i, f, g, o) -> (i, f, o, g); both biases in the input product
        order = torch.cat((torch.arange(0, 2 * H), torch.arange(3 * H, 4 * H), torch.arange(2 * H, 3 * H)))
        lstm = sampler.lstm
        param("lstm_ih_w", _f32(d(lstm.weight_ih)[order].t()))
        param("lstm_hh_w", _f32(d(lstm.weight_hh)[order].t()))
        param("lstm_b", _f32((d(lstm.bias_ih) + d(lstm.bias_hh))[order]))

        # sampler decoder; the head's non-latent rows carry the output de-normalisation
        dec = [m for m in sampler.decoder if isinstance(m, nn.Linear)]
        param("dec1_w", _f32(d(dec[0].weight).t()))
        param("dec1_b", _f32(d(dec[0].bias)))
        param("dec2_w", _f32(d(dec[1].weight).t()))
        param("dec2_b", _f32(d(dec[1].bias)))
        hw, hb = d(sampler.head.weight).clone(), d(sampler.head.bias).clone()
        os_, om = d(sampler.out_norm.std), d(sampler.out_norm.mean)
        hw[L:] = hw[L:] * os_[:, None]
        hb[L:] = hb[L:] * os_ + om
        param("head_w", _f32(hw.t()))
        param("head_b", _f32(hb))

        # manifold: raw decoder input g = (v_h, v_l, r_h, r_l, z, v_h^{i+1}); z-scoring folded
        cs, cm = d(man.cond_norm.std), d(man.cond_norm.mean)
        hs, hm = d(man.hip_velocity_norm.std), d(man.hip_velocity_norm.mean)
        n_cond = cs.numel()
        # the decoder input is z-scored explicitly (scale and shift per element), for the same
        # reason as u
        param("g_scale", _f32(torch.cat((1 / cs, torch.ones(L, dtype=torch.float64), 1 / hs))))
        param("g_shift", _f32(torch.cat((-cm / cs, torch.zeros(L, dtype=torch.float64), -hm / hs))))
        self.gate_full = man.cfg.gate_input == "full"
        gate = [m for m in man.decoder.gate if isinstance(m, nn.Linear)]
        param("gate1_w", _f32(d(gate[0].weight).t()))
        param("gate1_b", _f32(d(gate[0].bias)))
        self.n_cond = int(n_cond)
        param("gate2_w", _f32(d(gate[1].weight).t()))
        param("gate2_b", _f32(d(gate[1].bias)))
        param("gate3_w", _f32(d(gate[2].weight).t()))
        param("gate3_b", _f32(d(gate[2].bias)))
        layers = list(man.decoder.layers)
        w0, b0 = d(layers[0].weight), d(layers[0].bias)               # (E, in, out), (E, out)
        h0 = w0.shape[2]
        param("exp0_w", _f32(w0.permute(1, 0, 2).reshape(w0.shape[1], E * h0)))   # (in, E*out)
        param("exp0_b", _f32(b0.reshape(-1)))
        # layers 1 and 2 read (x_e, z, v_h^{i+1}): the (z, v_h) part is one product for both
        # layers and all experts; the x_e part a batched product whose weights are stored
        # divided by a per-expert, per-output scale (multiplied back after the product), so
        # that the int8 graph's one scale per tensor acts as one scale per output channel
        ms, mm = d(man.out_norm.std), d(man.out_norm.mean)
        shared_w, shared_b = [], []
        for k, layer in ((1, layers[1]), (2, layers[2])):
            w, b = d(layer.weight), d(layer.bias)
            size_x = w.shape[1] - (L + 3)
            wx, we = w[:, :size_x], w[:, size_x:]
            if k == 2:      # out = (sum_e g_e y_e) * s + m, as sum_e g_e = 1
                wx, we = wx * ms, we * ms
                b = b * ms + mm
            scale = wx.abs().amax(1, keepdim=True).clamp_min(1e-12)              # (E, 1, out)
            param(f"exp{k}_wx", _f32(wx / scale))                                 # (E, in, out)
            param(f"exp{k}_scale", _f32(scale))
            shared_w.append(we)                                                   # (E, L+3, out)
            shared_b.append(b)                                                    # (E, out)
        self.expert_out = [int(l.weight.shape[2]) for l in layers]
        param("exp_shared_w", _f32(torch.cat(shared_w, 2).permute(1, 0, 2).reshape(L + 3, -1)))  # (L+3, E*(h1+o2))
        param("exp_shared_b", _f32(torch.cat(shared_b, 1).reshape(-1)))

        # pose assembly (hip, lower..., upper...) and FK by depth level: the parents of one
        # level are all in the level before it
        assembly = [0] + list(sk.lower) + list(sk.upper)
        perm = np.empty(J, dtype=np.int64)
        perm[np.asarray(assembly)] = np.arange(J)
        index("assembly_to_joint", perm)
        levels = [[0]] + [[int(j) for j in level] for level in depth_levels(sk.parents)]
        self.level_sizes = [len(level) for level in levels]
        self.level_parents = []
        for above, level in zip(levels[:-1], levels[1:]):
            where = {j: i for i, j in enumerate(above)}
            self.level_parents.append(torch.as_tensor([where[int(sk.parents[j])] for j in level], dtype=torch.int64))
        level_order = [j for level in levels for j in level]
        index("level_to_joint", [level_order.index(j) for j in range(J)])
        slot = {j: a for a, j in enumerate(assembly)}
        index("assembly_to_level", [slot[j] for j in level_order])
        # the constant part of each joint's 4x4 local transform: its offset and the 1; the
        # root's translation is added to the positions at the end
        fk_local = torch.zeros(1, J, 4, 4)
        fk_local[0, 1:, :3, 3] = torch.as_tensor(sk.offsets, dtype=torch.float32)[torch.as_tensor(level_order[1:])]
        fk_local[0, :, 3, 3] = 1.0
        param("fk_local", fk_local)
        # heading and yaw matrices; index maps for the cross product (xyz -> yzx, zxy)
        index("xz_rows", [0, 2])
        param("cos_sin_sign", torch.tensor([1.0, -1.0]))
        yaw_basis = torch.zeros(2, 9)
        yaw_basis[0, [0, 8]] = 1.0                  # cos at (0, 0), (2, 2)
        yaw_basis[1, 2], yaw_basis[1, 6] = 1.0, -1.0  # sin at (0, 2), -sin at (2, 0)
        param("yaw_basis", yaw_basis)
        param("yaw_constant", torch.tensor([0.0, 0, 0, 0, 1, 0, 0, 0, 0]))
        param("horizontal", torch.tensor([1.0, 0.0, 1.0]))
        index("cross_a", [1, 2, 0])
        index("cross_b", [2, 0, 1])

    # --- pieces ---

    def _plu(self, x: Tensor) -> Tensor:
        ax = self.plu_alpha * x
        return torch.maximum(ax + self.plu_shift, torch.minimum(ax - self.plu_shift, x))

    def _orthonormal(self, six: Tensor) -> Tensor:
        """Gram-Schmidt of 6-D rotations (B, J, 6) -> (B, J, 3, 3) (rotations.sixd_to_matrix)."""
        a, b = six.split(3, -1)
        x = a / torch.linalg.norm(a, dim=-1, keepdim=True).clamp_min(1e-8)
        b = b - (x * b).sum(-1, keepdim=True) * x
        y = b / torch.linalg.norm(b, dim=-1, keepdim=True).clamp_min(1e-8)
        z = x.index_select(-1, self.cross_a) * y.index_select(-1, self.cross_b) \
            - x.index_select(-1, self.cross_b) * y.index_select(-1, self.cross_a)
        return torch.cat((x, y, z), -1).reshape(-1, six.shape[1], 3, 3).transpose(-1, -2)

    def _lstm(self, x: Tensor, h: Tensor, c: Tensor) -> Tuple[Tensor, Tensor]:
        H = self.lstm_size
        gates = _affine(x, self.lstm_ih_w, self.lstm_b) + _affine(h, self.lstm_hh_w)
        ifo = torch.sigmoid(gates[:, : 3 * H])
        g = torch.tanh(gates[:, 3 * H:])
        i, f, o = ifo.split(H, dim=1)
        c = f * c + i * g
        return o * torch.tanh(c), c

    def _step(self, hip_position, hip_rotation, rot6, lower_positions, hip_velocity, lower_velocity,
              target_hip_position, target_lower_positions, target_upper_rot6, dt, h, c):
        # No shape arithmetic on the batch size: every reshape has one free axis (-1), so the
        # exported graph carries no Shape/Gather/Concat chains for it.
        n, U, L, E, J = self.n_pos, self.n_upper, self.latent_size, self.experts, self.num_joints
        h0, h1, o2 = self.expert_out
        # heading psi: forward = (-lat_z, 0, lat_x), so (cos psi, sin psi) = (lat_x, -lat_z) / norm
        cs = (hip_rotation.index_select(1, self.xz_rows) @ self.facing_d).reshape(-1, 2) * self.cos_sin_sign
        cs = cs / torch.linalg.norm(cs, dim=-1, keepdim=True).clamp_min(1e-8)
        yaw = (cs @ self.yaw_basis + self.yaw_constant).reshape(-1, 3, 3)    # yaw(psi): character -> world
        yaw_t = yaw.transpose(1, 2)
        # every world vector the networks read, into character axes at once (row vectors)
        origin = hip_position * self.horizontal
        vec = torch.cat((hip_velocity[:, None], lower_velocity, (target_hip_position - origin)[:, None],
                         target_lower_positions, (hip_position - origin)[:, None], lower_positions), 1)
        motion, towards, at = (vec @ yaw).flatten(1).split(3 + 3 * n, 1)   # (v_h, v_l), (p_h_t, p_l_t), (p_h_i, p_l_i)
        r_u = rot6.index_select(1, self.upper_idx).flatten(1)
        # encoders, time-to-arrival embedding, LSTM
        u = (torch.cat((motion, r_u, towards, target_upper_rot6, at, r_u), -1) - self.u_mean) * self.u_inv_std
        state_n, target_n, current_n = u.split(self.block_size, 1)
        e1 = self._plu(torch.cat((_affine(state_n, self.enc1_w0, self.enc1_b0),
                                  _affine(target_n, self.enc1_w1, self.enc1_b1),
                                  _affine(target_n - current_n, self.enc1_w2, self.enc1_b2)), -1))
        s1, t1, o1 = e1.split(self.encoder_hidden, dim=1)
        e2 = self._plu(torch.cat((_affine(s1, self.enc2_w0, self.enc2_b0), _affine(t1, self.enc2_w1, self.enc2_b1),
                                  _affine(o1, self.enc2_w2, self.enc2_b2)), -1))
        if self.time_embedding:
            t = dt.clamp(max=self.time_clamp) if self.time_clamp > 0 else dt
            angle = t[:, None] / self.time_denominator
            parts = [torch.sin(angle), torch.cos(angle[:, : self.n_cos])]
            if self.time_padding:
                parts.append(torch.zeros_like(angle[:, :1]))
            e2 = e2 + torch.cat(parts, -1).index_select(1, self.time_gather)    # z_dt on all three encodings
        h, c = self._lstm(e2, h, c)
        # sampler decoder
        out = _affine(F.elu(_affine(F.elu(_affine(h, self.dec1_w, self.dec1_b)), self.dec2_w, self.dec2_b)),
                      self.head_w, self.head_b)
        z, hip_velocity_c, upper_delta, hip_rot_delta = out.split((L, 3, 6 * U, 6), -1)
        z = torch.tanh(z) * self.z_scale
        r_h = (yaw_t @ hip_rotation[:, :, :2]).transpose(1, 2).flatten(1)   # 6-D hip rotation, character axes
        # manifold decoder, experts on the leading axis
        r_l = rot6.index_select(1, self.lower_idx).flatten(1)
        g_in = torch.cat((motion, r_h, r_l, z, hip_velocity_c), -1) * self.g_scale + self.g_shift
        extra = g_in[:, self.n_cond:]                     # (z, v_h^{i+1}) z-scored
        gate_in = g_in if self.gate_full else g_in[:, : self.n_cond]
        gate = torch.softmax(_affine(F.elu(_affine(F.elu(_affine(gate_in, self.gate1_w, self.gate1_b)),
                                                   self.gate2_w, self.gate2_b)), self.gate3_w, self.gate3_b), -1)
        shared1, shared2 = _affine(extra, self.exp_shared_w, self.exp_shared_b).reshape(-1, E, h1 + o2) \
            .transpose(0, 1).split((h1, o2), -1)
        x = F.elu(_affine(g_in, self.exp0_w, self.exp0_b).reshape(-1, E, h0).transpose(0, 1))
        x = F.elu(torch.matmul(x, self.exp1_wx) * self.exp1_scale + shared1)
        x = torch.matmul(x, self.exp2_wx) * self.exp2_scale + shared2
        mout = (gate.t()[:, :, None] * x).sum(0)
        v_l_next_c, r_l_delta = mout.split((3 * n, 6 * self.n_lower), -1)
        # back to the world
        vel = torch.cat((hip_velocity_c, v_l_next_c), -1).reshape(-1, 1 + n, 3) @ yaw_t
        hip_velocity_next, lower_velocity_next = vel.split((1, n), 1)
        hip_velocity_next = hip_velocity_next.reshape(-1, 3)
        six = (torch.cat((r_h, r_l, r_u), -1) + torch.cat((hip_rot_delta, r_l_delta, upper_delta), -1)).reshape(-1, J, 6)
        mats = self._orthonormal(six)
        hip_mat, rest = mats.split((1, J - 1), 1)
        hip_mat = yaw[:, None] @ hip_mat                                    # (B, 1, 3, 3), world axes
        rot6_hip = hip_mat[..., :2].transpose(-1, -2).reshape(-1, 1, 6)
        rot6_next = torch.cat((rot6_hip, six[:, 1:]), 1).index_select(1, self.assembly_to_joint)
        local = torch.cat((hip_mat, rest), 1).index_select(1, self.assembly_to_level)
        hip_position_next = hip_position + hip_velocity_next
        positions = self._fk(local) + hip_position_next[:, None]
        return (hip_position_next, hip_mat.reshape(-1, 3, 3), rot6_next, lower_positions + lower_velocity_next,
                hip_velocity_next, lower_velocity_next, h, c, positions)

    def _fk(self, local: Tensor) -> Tensor:
        """(B, J, 3, 3) local rotations in level order -> (B, J, 3) positions relative to the
        root's, in joint order: one batched 4x4 product per tree depth."""
        transform = F.pad(local, (0, 1, 0, 1)) + self.fk_local
        levels = transform.split(self.level_sizes, 1)
        world = [levels[0]]
        for parents, level in zip(self.level_parents, levels[1:]):
            world.append(world[-1].index_select(1, parents) @ level)
        return torch.cat(world, 1)[:, :, :3, 3].index_select(1, self.level_to_joint)

    # --- the FastStepper interface ---

    def forward(self, hip_position, hip_rotation, rot6, lower_positions, hip_velocity, lower_velocity,
                target_hip_position, target_lower_positions, target_upper_rot6, dt, h, c, noise=None):
        if noise is not None:
            raise ValueError("the compact step has no noise input; use FastStepper for seeded transitions")
        return self._step(hip_position, hip_rotation, rot6, lower_positions, hip_velocity, lower_velocity,
                          target_hip_position, target_lower_positions, target_upper_rot6, dt, h, c)

    def observe(self, *inputs, noise=None):
        out = self.forward(*inputs, noise=noise)
        return out[6], out[7]

    def _apply(self, fn, recurse=True):
        super()._apply(fn, recurse)
        self.level_parents = [fn(t) for t in self.level_parents]
        return self


class _Exportable(nn.Module):
    def __init__(self, stepper: CompactStepper):
        super().__init__()
        self.stepper = stepper

    def forward(self, *inputs):
        return self.stepper._step(*inputs)


def export_compact_onnx(stepper: CompactStepper, path, weights: str = "float32", opset: int = 17,
                        min_quantized_weights: int = MIN_QUANTIZED_WEIGHTS, keep_float: tuple = FEATURE_PRODUCTS) -> str:
    """Export the compact step (inputs :data:`~motion_transition.inference.fast.STEP_INPUTS`,
    outputs :data:`~motion_transition.inference.fast.STEP_OUTPUTS`, batch axis dynamic) to
    ONNX. ``weights="int8"``: then quantize every weight product with at least
    ``min_quantized_weights`` weights (:func:`quantized_products`; onnxruntime dynamic
    quantization); ``keep_float``: prefixes of weight names (``"lstm"``, ``"enc"``, ``"dec"``,
    ``"head"``, ``"gate"``, ``"exp"``, ...) whose products stay float32, by default
    :data:`FEATURE_PRODUCTS`; ``()`` quantizes all. The file is written atomically; returns
    its path."""
    if weights not in WEIGHT_FORMATS:
        raise ValueError(f"weights must be one of {WEIGHT_FORMATS}, not {weights!r}")
    import onnx

    path = Path(path)
    args = example_inputs(stepper, batch=2)
    dynamic = {name: {0: "batch"} for name in STEP_INPUTS + STEP_OUTPUTS}

    def write(tmp):
        float_path = Path(tmp + ".float32.onnx")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                torch.onnx.export(_Exportable(stepper).eval(), args, str(float_path), dynamo=False,
                                  input_names=list(STEP_INPUTS), output_names=list(STEP_OUTPUTS),
                                  opset_version=opset, do_constant_folding=True, dynamic_axes=dynamic)
            keep_step_inputs(float_path, args)
            if weights == "float32":
                float_path.replace(tmp)
            else:
                _quantize_int8(float_path, Path(tmp), onnx.load(str(float_path)), min_quantized_weights,
                               tuple(keep_float))
        finally:
            float_path.unlink(missing_ok=True)

    atomic.write_with(path, write)
    return str(path)


def quantized_products(model, min_weights: int = MIN_QUANTIZED_WEIGHTS, keep_float: tuple = ()) -> dict:
    """The products of an ONNX model that the int8 export quantizes: ``{"per_channel": [...],
    "per_tensor": [...]}`` node names. A 2-D weight initializer of at least ``min_weights``
    values gets one scale per output channel; a 3-D one (the
    experts, stored pre-divided by their per-channel scales) one scale per tensor, which is
    what onnxruntime's batched integer product takes."""
    from onnx import numpy_helper

    inits = {i.name: i for i in model.graph.initializer}
    found = {"per_channel": [], "per_tensor": []}
    for node in model.graph.node:
        if node.op_type == "MatMul" and node.input[1] in inits:
            w = numpy_helper.to_array(inits[node.input[1]])
            name = node.input[1].split(".")[-1]
            if w.size >= min_weights and w.ndim in (2, 3) and not name.startswith(tuple(keep_float)):
                found["per_channel" if w.ndim == 2 else "per_tensor"].append(node.name)
    return found


def _quantize_int8(src: Path, dst: Path, model, min_weights: int, keep_float: tuple) -> None:
    from onnxruntime.quantization import QuantType, quantize_dynamic

    nodes = quantized_products(model, min_weights, keep_float)
    middle = Path(str(dst) + ".per_channel.onnx")
    # the quantizer logs advice on the root logger at WARNING level on every call
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            quantize_dynamic(str(src), str(middle), weight_type=QuantType.QInt8, per_channel=True,
                             op_types_to_quantize=["MatMul"], nodes_to_quantize=nodes["per_channel"])
            if nodes["per_tensor"]:
                quantize_dynamic(str(middle), str(dst), weight_type=QuantType.QInt8, per_channel=False,
                                 op_types_to_quantize=["MatMul"], nodes_to_quantize=nodes["per_tensor"])
            else:
                middle.replace(dst)
    finally:
        root.setLevel(level)
        middle.unlink(missing_ok=True)


class BoundLoop:
    """Frames of one batch of characters run back to back by onnxruntime on bound buffers
    (``IOBinding``): the recurrent outputs of frame ``k`` are written straight into the input
    buffers of frame ``k + 1`` (two buffer sets, used in turn), so a frame allocates and
    copies nothing. The loop a game would run::

        loop = BoundLoop("step.onnx", batch=1)
        loop.start(state, target, h, c)        # tensors or arrays, FastStepper's layout
        for dt in range(30, 0, -1):
            positions = loop.step(dt)         # (B, J, 3) view, valid until the next step

    Works with any graph of the step's inputs and outputs (the exact or the compact one,
    float32 or int8).
    """

    def __init__(self, path, batch: int, threads: int = 1):
        self.session = onnx_session(path, threads)
        inputs = {i.name: i for i in self.session.get_inputs()}
        if list(inputs) != list(STEP_INPUTS):
            raise ValueError(f"{path}: not a step graph (inputs {list(inputs)}, expected {list(STEP_INPUTS)})")
        shapes = {}
        for name, meta in inputs.items():
            shapes[name] = (int(batch),) + tuple(int(d) for d in meta.shape[1:])
        self.batch = int(batch)
        recurrent = STEP_INPUTS[:6] + ("h", "c")
        self._buffers = [{n: np.zeros(shapes[n], np.float32) for n in recurrent} for _ in range(2)]
        self._target = {n: np.zeros(shapes[n], np.float32) for n in STEP_INPUTS[6:9]}
        self._dt = np.zeros(shapes["dt"], np.float32)
        positions_shape = (int(batch), shapes["rot6"][1], 3)     # the output's own shape may be symbolic
        self.positions = np.zeros(positions_shape, np.float32)
        self._bindings = []
        for k in range(2):
            read, write = self._buffers[k], self._buffers[1 - k]
            binding = self.session.io_binding()
            for name in STEP_INPUTS:
                array = read.get(name, self._target.get(name, self._dt if name == "dt" else None))
                binding.bind_input(name, "cpu", 0, np.float32, list(array.shape), array.ctypes.data)
            for name, out in zip(STEP_OUTPUTS, recurrent + ("positions",)):
                array = self.positions if out == "positions" else write[out]
                binding.bind_output(name, "cpu", 0, np.float32, list(array.shape), array.ctypes.data)
            self._bindings.append(binding)
        self._turn = 0

    def start(self, state, target, h, c) -> None:
        """Copy a start state (6 arrays), target (3) and LSTM state into the buffers."""
        values = list(state) + [h, c]
        buffers = self._buffers[0]
        for name, value in zip(STEP_INPUTS[:6] + ("h", "c"), values):
            np.copyto(buffers[name], np.asarray(value, dtype=np.float32).reshape(buffers[name].shape))
        for name, value in zip(STEP_INPUTS[6:9], target):
            np.copyto(self._target[name], np.asarray(value, dtype=np.float32).reshape(self._target[name].shape))
        self._turn = 0

    def step(self, dt) -> np.ndarray:
        """One frame with ``dt`` frames to the target (a number or (B,)); returns the joint
        positions (B, J, 3), a buffer overwritten by the next step."""
        self._dt[...] = dt
        self.session.run_with_iobinding(self._bindings[self._turn])
        self._turn = 1 - self._turn
        return self.positions

    def state(self):
        """The current state: (6 state arrays, h, c), copies."""
        buffers = self._buffers[self._turn]
        return tuple(buffers[n].copy() for n in STEP_INPUTS[:6]), buffers["h"].copy(), buffers["c"].copy()
