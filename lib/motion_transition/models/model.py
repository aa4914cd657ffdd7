"""The whole model of Tang et al. 2022 in one file: the motion manifold and the transition sampler.

* :class:`MotionManifold` — a conditional VAE (spec section 2). Encoder ``q(z | c^i, c^{i+1})``;
  decoder = conditional mixture of experts predicting the next lower body
  ``(v_L^{i+1}, ṙ_L^{i+1})`` from ``c^i = {v_h^i, v_L^i, r_h^i, r_L^i}``, ``v_h^{i+1}`` and ``z``.
* :class:`TransitionSampler` — state/target/offset encoders, the time-to-arrival embedding
  ``z_dt``, the scheduled target noise ``z_target``, an LSTM and the parse decoder (section 3);
  it drives the frozen manifold decoder one frame at a time.
* :class:`CharacterState` and :func:`advance` — the kinematic bookkeeping shared by both: one
  frame of a character in world terms, and how predicted deltas in the character frame move it.

All network inputs at frame ``i`` live in frame ``i``'s character axes (conventions); every
input and output is z-scored with statistics of the training split (buffers of the modules, so
a checkpoint carries them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.profiler import record_function

from motion_transition.data import rotations as rot
from motion_transition.data.features import heading, rotation_to_character, to_character
from motion_transition.data.skeleton import Skeleton
# The kinematic bookkeeping lives in its own module; its names are part of this one's API (__all__).
from motion_transition.models.character import CharacterState, advance, blend_states, state_positions, with_fk_legs

__all__ = [
    "CharacterState", "advance", "blend_states", "state_positions", "with_fk_legs", "ManifoldConfig",
    "SamplerConfig", "PLU", "Standardizer", "target_noise_scale", "time_to_arrival_embedding",
    "TimeEmbeddingTable", "time_embedding_table", "noise_mask", "noise_schedule", "StepperRefusal",
    "require_implemented", "require_manifold_path", "condition_inputs", "decoded_joints", "condition_size",
    "ExpertLayer", "MixtureDecoder", "MotionManifold", "TransitionSampler",
]

# --- configs ---------------------------------------------------------------------------------


@dataclass
class ManifoldConfig:
    latent_size: int = 32          # [open] the paper does not state it; 32 is common (Ling et al. 2020)
    hidden_size: int = 256         # [paper] encoder and expert width
    experts: int = 6               # [paper] fewer was worse
    gate_hidden: int = 256         # [open]
    gate_input: str = "full"       # [open] "full": the whole decoder input; "condition": c^i only
    blend: str = "outputs"         # [open] "outputs" (the paper's wording) or "weights" (MANN-style)
    # The paper's Table 1 variants of the manifold. variational False: the auto-encoder row
    # (z = μ, no sampling and no L_kl). hip_condition False: the VAE row without the hip
    # condition (v_h^{i+1} not fed to the experts, so z alone must carry where the hip goes).
    variational: bool = True       # [paper] a conditional VAE
    hip_condition: bool = True     # [paper] v_h^{i+1} fed to every expert layer
    # Table 2's full-body manifold ("full"): c^i adds r_U^i and the decoder predicts ṙ_U too, so
    # the sampler chooses only z and the hip. Table 1's rotation-based lower body ("rotations"):
    # c^i = {v_h, r_h, r_L} and the decoder predicts ṙ_L only, the leg positions following by FK;
    # [open] its L_rec is the rotation term alone (it has no positions to compare), L_foot reads
    # the FK feet, and L_bone is dropped (FK keeps every bone its length, so the term is zero).
    body: str = "lower"            # [paper] "lower" (the method) or "full"
    lower_body: str = "positions"  # [paper] "positions" (p_L, v_L and r_L: the method) or "rotations"

    def __post_init__(self):
        if self.body not in ("lower", "full"):
            raise ValueError(f"ManifoldConfig.body must be 'lower' or 'full', not {self.body!r}")
        if self.lower_body not in ("positions", "rotations"):
            raise ValueError(f"ManifoldConfig.lower_body must be 'positions' or 'rotations', not {self.lower_body!r}")


@dataclass
class SamplerConfig:
    encoder_hidden: int = 512      # [paper]
    encoding_size: int = 256       # [paper]
    lstm_size: int = 1024          # [paper]
    decoder_hidden: tuple = (512, 256)  # [paper]
    z_scale: float = 4.5           # [paper] tanh(.) * 4.5
    # Time-to-arrival embedding z_dt.
    time_embedding: bool = True
    time_embedding_size: int = 256  # the d of the sinusoid; dims beyond it get no embedding
    time_embedding_clamp: float = 30.0  # [open] dt is clamped to this before embedding (0 = no clamp)
    # Scheduled target noise z_target.
    target_noise: bool = True
    target_noise_std: float = 0.5   # [open] the paper says "variance 0.5"; peers use std 0.5 (used here)
    t_zero: float = 5.0             # [paper]
    t_period: float = 30.0          # [paper]
    noise_decay: bool = True        # False: constant noise (lambda = 1) at every dt
    noise_on: tuple = ("target", "offset")  # [paper] the encodings that receive it
    context_frames: int = 10        # [open] the LSTM is warmed on these
    # What the parse decoder's outputs drive: "manifold" (the method: z and v_h through the
    # frozen manifold decoder) or "direct" (RTN, Harvey et al. 2020, as the paper's Table 1
    # retrains it: the decoder predicts the hip velocity and every joint's rotation change
    # itself, and the leg positions follow by forward kinematics).
    next_frame: str = "manifold"


# --- small pieces ----------------------------------------------------------------------------


class PLU(nn.Module):
    """Piecewise linear unit (Nicolae 2018): ``max(α(x+c)-c, min(α(x-c)+c, x))``."""

    def __init__(self, alpha: float = 0.1, c: float = 1.0):
        super().__init__()
        self.alpha, self.c = alpha, c

    def forward(self, x):
        return torch.maximum(self.alpha * (x + self.c) - self.c, torch.minimum(self.alpha * (x - self.c) + self.c, x))


class Standardizer(nn.Module):
    """z-scoring with fixed statistics, stored as buffers so checkpoints carry them."""

    def __init__(self, size: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(size))
        self.register_buffer("std", torch.ones(size))

    def set(self, mean, std, min_std: float = 1e-3):
        self.mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.std.copy_(torch.as_tensor(std, dtype=torch.float32).clamp_min(min_std))

    def forward(self, x):
        return (x - self.mean) / self.std

    def inverse(self, x):
        return x * self.std + self.mean


def target_noise_scale(dt, t_zero: float = 5.0, t_period: float = 30.0):
    """``λ(dt) = clamp((dt - t_zero) / (t_period - t_zero), 0, 1)``: no noise in the last
    ``t_zero`` frames, full noise from ``t_period`` frames away."""
    dt = torch.as_tensor(dt, dtype=torch.float32)
    return ((dt - t_zero) / (t_period - t_zero)).clamp(0.0, 1.0)


def time_to_arrival_embedding(dt, size: int, total_size: int | None = None, clamp: float = 0.0):
    """Sinusoidal ``z_dt`` (..., total_size): ``z[2k] = sin(dt / 10000^(2k/size))``,
    ``z[2k+1] = cos(...)``; zeros beyond ``size``. ``dt`` is clamped to ``clamp`` when > 0."""
    total_size = total_size or size
    dt = torch.as_tensor(dt, dtype=torch.float32)
    if clamp and clamp > 0:
        dt = dt.clamp(max=clamp)
    k = torch.arange(0, size, 2, dtype=torch.float32)
    angle = dt[..., None] / torch.pow(10000.0, k / size)
    z = torch.zeros(dt.shape + (total_size,))
    z[..., 0:size:2] = torch.sin(angle)
    z[..., 1:size:2] = torch.cos(angle[..., : size // 2])
    return z


# --- the config-dependent pieces of a step, for every stepper -------------------------------
# The eager sampler below and the fast and compact steppers of motion_transition.inference take
# these from here, so that a config field means the same in each; a stepper lists the fields
# it implements and refuses a config with any other (require_implemented).


@dataclass(frozen=True)
class TimeEmbeddingTable:
    """``z_dt`` as a gather from one row ``[sin(angle), cos(angle[:n_cos]), 0]``:
    ``angle = min(dt, clamp) / denominator`` (no clamp when ``clamp`` is 0), then element
    ``gather[j]`` of the row is encoding element ``j`` — equal, operation for operation, to
    :func:`time_to_arrival_embedding`."""

    denominator: torch.Tensor   # (size / 2,) 10000^(2k / size)
    gather: torch.Tensor        # (encoding_size,) int64 slots of the row; n_sin + n_cos is the zero
    n_cos: int
    padded: bool                # encoding_size > size: some elements are the zero slot
    clamp: float


def time_embedding_table(cfg: "SamplerConfig") -> TimeEmbeddingTable:
    size, total = int(cfg.time_embedding_size), int(cfg.encoding_size)
    k = torch.arange(0, size, 2, dtype=torch.float32)
    n_sin, n_cos = len(k), size // 2
    gather = torch.full((total,), n_sin + n_cos, dtype=torch.int64)
    sin_slots, cos_slots = torch.arange(total)[0:size:2], torch.arange(total)[1:size:2]
    gather[sin_slots] = torch.arange(len(sin_slots))
    gather[cos_slots] = n_sin + torch.arange(len(cos_slots))
    return TimeEmbeddingTable(torch.pow(10000.0, k / size), gather, n_cos, size < total,
                              float(cfg.time_embedding_clamp or 0.0))


def noise_mask(cfg: "SamplerConfig") -> torch.Tensor:
    """(3,) which encodings (state, target, offset) receive ``z_target``: the state never does."""
    return torch.tensor([0.0, float("target" in cfg.noise_on), float("offset" in cfg.noise_on)])


def noise_schedule(cfg: "SamplerConfig") -> tuple[bool, bool, float, float]:
    """(noise on, decays with dt, t_zero, t_period) of ``λ(dt)`` (:func:`target_noise_scale`);
    without decay ``λ = 1`` at every ``dt``."""
    return bool(cfg.target_noise), bool(cfg.noise_decay), float(cfg.t_zero), float(cfg.t_period)


class StepperRefusal(ValueError):
    """A fast stepper does not implement this model (RTN, a manifold without the hip condition,
    a config field it does not know): run the eager model instead."""


def require_implemented(config, implemented, stepper: str) -> None:
    """Refuse a config with a field ``stepper`` does not implement (a knob added to a config
    class must be implemented, or explicitly declared irrelevant, by every stepper)."""
    unknown = sorted({f.name for f in fields(config)} - set(implemented))
    if unknown:
        raise StepperRefusal(f"{stepper} does not implement {type(config).__name__} field(s) {', '.join(unknown)}")


def require_manifold_path(config, stepper: str, manifold_config=None) -> None:
    """Refuse a sampler whose decoder drives no manifold (RTN, ``next_frame="direct"``), or drives
    one other than the method's (experts not fed the hip, a full-body or rotation-based one): the fast steppers implement
    the method's step only; the paper's other rows run in the eager model. (An auto-encoder
    manifold steps as the VAE does: a step decodes the sampler's ``z`` either way.)"""
    if getattr(config, "next_frame", "manifold") != "manifold":
        raise StepperRefusal(f"{stepper} implements the method's manifold step, not next_frame={config.next_frame!r} "
                         f"(RTN): use the eager TransitionSampler")
    if manifold_config is None:
        return
    if not getattr(manifold_config, "hip_condition", True):
        raise StepperRefusal(f"{stepper} implements the manifold whose experts are fed the hip, not hip_condition=False: "
                             f"use the eager TransitionSampler")
    for name, method in (("body", "lower"), ("lower_body", "positions")):
        if getattr(manifold_config, name, method) != method:
            raise StepperRefusal(f"{stepper} implements the method's manifold ({name}={method!r}), not "
                                 f"{name}={getattr(manifold_config, name)!r}: use the eager TransitionSampler")


# --- the manifold's condition ------------------------------------------------------------


def condition_inputs(state: CharacterState, skeleton: Skeleton, cfg: ManifoldConfig | None = None):
    """``c^i`` in frame ``i``'s character axes and the heading ``ψ_i``: ``(v_h, v_L, r_h, r_L)``
    for the method's manifold (``cfg`` None or default); without ``v_L`` for a rotation-based
    lower body; with ``r_U`` appended for a full-body manifold.

    Returns (condition (B, :func:`condition_size`), psi (B,)); (B, 3 + 18 + 6 + 48) for the method.
    """
    cfg = cfg or ManifoldConfig()
    psi = heading(state.hip_rotation, skeleton)
    v_h = to_character(state.hip_velocity[:, None], psi)[:, 0]
    r_h = rot.matrix_to_sixd(rotation_to_character(state.hip_rotation, psi))
    parts = [v_h]
    if cfg.lower_body == "positions":
        parts.append(to_character(state.lower_velocity, psi).flatten(1))
    parts += [r_h, state.rot6[:, decoded_joints(skeleton, cfg)].flatten(1)]
    return torch.cat(parts, dim=-1), psi


def decoded_joints(skeleton: Skeleton, cfg: ManifoldConfig | None = None) -> list[int]:
    """The joints whose local rotation the manifold's condition holds and its decoder changes:
    the legs, then (full body) every upper-body joint."""
    cfg = cfg or ManifoldConfig()
    return list(skeleton.lower) + (list(skeleton.upper) if cfg.body == "full" else [])


def condition_size(skeleton: Skeleton, cfg: ManifoldConfig | None = None) -> int:
    cfg = cfg or ManifoldConfig()
    velocities = 3 * len(skeleton.lower_positional) if cfg.lower_body == "positions" else 0
    return 3 + velocities + 6 + 6 * len(decoded_joints(skeleton, cfg))


# --- the motion manifold ---------------------------------------------------------------------


class ExpertLayer(nn.Module):
    """``E`` linear experts of the same shape, evaluated together: (B, in) -> (B, E, out),
    or blended by weights first: (B, in), (B, E) -> (B, out)."""

    def __init__(self, experts: int, size_in: int, size_out: int):
        super().__init__()
        bound = 1.0 / math.sqrt(size_in)
        self.weight = nn.Parameter(torch.empty(experts, size_in, size_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(experts, size_out).uniform_(-bound, bound))

    def forward(self, x):
        if x.dim() == 2:
            return torch.einsum("bi,eio->beo", x, self.weight) + self.bias
        return torch.einsum("bei,eio->beo", x, self.weight) + self.bias

    def blended(self, x, gate):
        weight = torch.einsum("be,eio->bio", gate, self.weight)
        return torch.bmm(x[:, None], weight)[:, 0] + gate @ self.bias


class MixtureDecoder(nn.Module):
    """The conditional mixture of experts: 3 layers per expert, ``z`` and ``v_h^{i+1}`` fed to
    every layer (Ling et al. 2020), a softmax gate over the experts."""

    def __init__(self, cond: int, latent: int, out: int, cfg: ManifoldConfig):
        super().__init__()
        extra = latent + (3 if cfg.hip_condition else 0)
        self.cfg = cfg
        h = cfg.hidden_size
        self.layers = nn.ModuleList([ExpertLayer(cfg.experts, cond + extra, h), ExpertLayer(cfg.experts, h + extra, h),
                                     ExpertLayer(cfg.experts, h + extra, out)])
        gate_in = cond + extra if cfg.gate_input == "full" else cond
        self.gate = nn.Sequential(nn.Linear(gate_in, cfg.gate_hidden), nn.ELU(), nn.Linear(cfg.gate_hidden, cfg.gate_hidden),
                                  nn.ELU(), nn.Linear(cfg.gate_hidden, cfg.experts))

    def gate_weights(self, cond, extra):
        gate_in = torch.cat((cond, extra), -1) if self.cfg.gate_input == "full" else cond
        return torch.softmax(self.gate(gate_in), dim=-1)

    def forward(self, cond, hip_velocity_next, z, return_gate: bool = False):
        extra = torch.cat((z, hip_velocity_next), dim=-1) if self.cfg.hip_condition else z
        gate = self.gate_weights(cond, extra)
        if self.cfg.blend == "weights":
            x = cond
            for k, layer in enumerate(self.layers):
                x = layer.blended(torch.cat((x, extra), -1), gate)
                if k < len(self.layers) - 1:
                    x = F.elu(x)
            out = x
        else:
            experts = gate.shape[-1]
            x = self.layers[0](torch.cat((cond, extra), -1))
            extra_e = extra[:, None].expand(-1, experts, -1)
            for layer in self.layers[1:]:
                x = layer(torch.cat((F.elu(x), extra_e), -1))
            out = (gate[..., None] * x).sum(1)
        return (out, gate) if return_gate else out


class MotionManifold(nn.Module):
    """The CVAE: ``encode(c^i, c^{i+1}) -> (μ, log σ²)`` and the frozen-able decoder
    :meth:`decode_next` used by the sampler."""

    def __init__(self, skeleton: Skeleton, cfg: ManifoldConfig = ManifoldConfig()):
        super().__init__()
        self.cfg = cfg
        self.skeleton = skeleton
        cond = condition_size(skeleton, cfg)
        self.n_pos = len(skeleton.lower_positional) if cfg.lower_body == "positions" else 0
        self.joints = decoded_joints(skeleton, cfg)
        self.n_rot = len(self.joints)
        out = 3 * self.n_pos + 6 * self.n_rot
        h = cfg.hidden_size
        self.encoder = nn.Sequential(nn.Linear(2 * cond, h), nn.ELU(), nn.Linear(h, h), nn.ELU(), nn.Linear(h, 2 * cfg.latent_size))
        self.decoder = MixtureDecoder(cond, cfg.latent_size, out, cfg)
        self.cond_norm = Standardizer(cond)
        self.hip_velocity_norm = Standardizer(3)
        self.out_norm = Standardizer(out)

    @property
    def full_body(self) -> bool:
        return self.cfg.body == "full"

    def condition(self, state: CharacterState):
        """(``c^i`` of ``state`` as this manifold reads it, ``ψ_i``): :func:`condition_inputs`."""
        return condition_inputs(state, self.skeleton, self.cfg)

    def encode(self, cond, cond_next):
        mu, logvar = self.encoder(torch.cat((self.cond_norm(cond), self.cond_norm(cond_next)), -1)).chunk(2, dim=-1)
        return mu, logvar

    def decode(self, cond, hip_velocity_next_c, z, return_gate: bool = False):
        """Raw decoder: (B, cond), (B, 3), (B, latent) -> lower_velocity_c (B, 6, 3) (None for a
        rotation-based lower body), rot6_delta (B, |decoded_joints|, 6) [, gate (B, E)]."""
        res = self.decoder(self.cond_norm(cond), self.hip_velocity_norm(hip_velocity_next_c), z, return_gate)
        out, gate = res if return_gate else (res, None)
        out = self.out_norm.inverse(out)
        v = out[:, : 3 * self.n_pos].reshape(-1, self.n_pos, 3) if self.n_pos else None
        dr = out[:, 3 * self.n_pos:].reshape(-1, self.n_rot, 6)
        return (v, dr, gate) if return_gate else (v, dr)

    def step_targets(self, state: CharacterState, nxt: CharacterState, psi):
        """The raw decoder output (B, out) of a ground-truth step ``state -> nxt`` (``ψ`` of
        ``state``): what the output z-scoring is fitted to."""
        parts = [to_character(nxt.lower_velocity, psi).flatten(1)] if self.n_pos else []
        parts.append((nxt.rot6[:, self.joints] - state.rot6[:, self.joints]).flatten(1))
        return torch.cat(parts, -1)

    def decode_next(self, state: CharacterState, hip_velocity_next_c, hip_rot6_next_c, z, upper_rot6=None,
                    condition=None, return_gate: bool = False):
        """One step of the manifold: the current frame, the next hip (velocity and 6-D rotation
        in the current character axes) and ``z`` -> the next :class:`CharacterState` [, gate].
        ``upper_rot6``: the sampler's upper body (ignored by a full-body manifold, which makes
        its own; ``None`` keeps the current one). ``condition``: :meth:`condition` of ``state``
        when the caller has it already."""
        sk = self.skeleton
        cond, psi = condition if condition is not None else self.condition(state)
        v_l, dr, gate = self.decode(cond, hip_velocity_next_c, z, return_gate=True)
        r = state.rot6[:, self.joints] + dr
        n_lower = len(sk.lower)
        if self.full_body:
            upper_rot6 = r[:, n_lower:]
        placeholder = v_l if v_l is not None else torch.zeros_like(state.lower_velocity)
        nxt = advance(state, psi, sk, hip_velocity_next_c, hip_rot6_next_c, placeholder, r[:, :n_lower], upper_rot6)
        if v_l is None:
            nxt = with_fk_legs(state, nxt, sk)
        return (nxt, gate) if return_gate else nxt


# --- the transition sampler ------------------------------------------------------------------


class TransitionSampler(nn.Module):
    """Chooses ``(z, v_h^{i+1})`` for the frozen manifold decoder, and ``ṙ_U``, ``ṙ_h``.

    Inputs at frame ``i`` towards target ``t`` (``dt = t - i``), in frame ``i``'s axes:
    state ``(v_h^i, v_L^i, r_U^i)``; target ``(p_h^t, p_L^t, r_U^t)``; offset =
    target minus current of ``(r_U, p_L, p_h)`` with ``p_L`` z-scored first.
    """

    def __init__(self, skeleton: Skeleton, manifold: MotionManifold, cfg: SamplerConfig = SamplerConfig()):
        super().__init__()
        self.cfg = cfg
        self.skeleton = skeleton
        self.manifold = manifold
        for p in self.manifold.parameters():
            p.requires_grad_(False)
        n_u, n_p = len(skeleton.upper), len(skeleton.lower_positional)
        state_size = 3 + 3 * n_p + 6 * n_u
        target_size = 3 + 3 * n_p + 6 * n_u
        e, h = cfg.encoding_size, cfg.encoder_hidden
        self.state_encoder = nn.Sequential(nn.Linear(state_size, h), PLU(), nn.Linear(h, e), PLU())
        self.target_encoder = nn.Sequential(nn.Linear(target_size, h), PLU(), nn.Linear(h, e), PLU())
        self.offset_encoder = nn.Sequential(nn.Linear(target_size, h), PLU(), nn.Linear(h, e), PLU())
        self.lstm = nn.LSTMCell(3 * e, cfg.lstm_size)
        sizes = (cfg.lstm_size, *cfg.decoder_hidden)
        self.decoder = nn.Sequential(*[m for a, b in zip(sizes[:-1], sizes[1:]) for m in (nn.Linear(a, b), nn.ELU())])
        if cfg.next_frame not in ("manifold", "direct"):
            raise ValueError(f"next_frame must be 'manifold' or 'direct', not {cfg.next_frame!r}")
        self.direct = cfg.next_frame == "direct"
        # RTN chooses no z: its decoder outputs the leg rotations the manifold would.
        self.latent_size = 0 if self.direct else manifold.cfg.latent_size
        self.n_upper = n_u
        self.n_lower = len(skeleton.lower)
        # On a full-body manifold the sampler chooses z and the hip only (Table 2).
        self.predicts_upper = self.direct or not manifold.full_body
        frame_size = 3 + (6 * n_u if self.predicts_upper else 0) + 6 + (6 * self.n_lower if self.direct else 0)
        self.head = nn.Linear(sizes[-1], self.latent_size + frame_size)
        self.state_norm = Standardizer(state_size)
        self.target_norm = Standardizer(target_size)
        self.offset_norm = Standardizer(target_size)
        self.lower_position_norm = Standardizer(3 * n_p)
        self.out_norm = Standardizer(frame_size)
        # An analysis knob, not a model setting: "zeros" or "prior" (N(0, I) draws from torch's
        # global generator) replaces the z the sampler chooses, to show what its z does.
        self.latent_override: str | None = None

    def train(self, mode: bool = True):
        super().train(mode)
        self.manifold.eval()  # frozen: no dropout/batch statistics, no gradient
        return self

    # --- inputs ---

    def encoder_inputs(self, state: CharacterState, target: CharacterState):
        """Raw (unnormalised) state, target and offset vectors and the heading ``ψ_i``."""
        sk = self.skeleton
        psi = heading(state.hip_rotation, sk)
        v_h = to_character(state.hip_velocity[:, None], psi)[:, 0]
        v_l = to_character(state.lower_velocity, psi).flatten(1)
        r_u = state.rot6[:, sk.upper].flatten(1)
        origin = state.hip_position * state.hip_position.new_tensor([1.0, 0.0, 1.0])
        p_h_t = to_character((target.hip_position - origin)[:, None], psi)[:, 0]
        p_h_i = to_character((state.hip_position - origin)[:, None], psi)[:, 0]
        p_l_t = to_character(target.lower_positions, psi).flatten(1)
        p_l_i = to_character(state.lower_positions, psi).flatten(1)
        r_u_t = target.rot6[:, sk.upper].flatten(1)
        state_in = torch.cat((v_h, v_l, r_u), -1)
        target_in = torch.cat((p_h_t, p_l_t, r_u_t), -1)
        offset_in = torch.cat((
            p_h_t - p_h_i,
            self.lower_position_norm(p_l_t) - self.lower_position_norm(p_l_i),
            r_u_t - r_u,
        ), -1)
        return state_in, target_in, offset_in, psi

    def noise_scale(self, dt):
        if not self.cfg.noise_decay:
            return torch.ones_like(torch.as_tensor(dt, dtype=torch.float32))
        return target_noise_scale(dt, self.cfg.t_zero, self.cfg.t_period)

    def time_embedding(self, dt):
        return time_to_arrival_embedding(dt, self.cfg.time_embedding_size, self.cfg.encoding_size,
                                         self.cfg.time_embedding_clamp)

    def initial_hidden(self, batch: int, device=None):
        z = torch.zeros(batch, self.cfg.lstm_size, device=device)
        return z, z.clone()

    def draw_noise(self, batch: int, generator=None):
        """One ``z_target`` draw per encoding (B, 2, encoding_size), standard deviation as configured.

        [open] The paper does not say how often the noise is drawn; here once per transition,
        held for all its frames and scaled at each by ``λ(dt)``, so that one query gives one
        consistent variation rather than per-frame jitter."""
        return torch.randn(batch, 2, self.cfg.encoding_size, generator=generator) * self.cfg.target_noise_std

    def step(self, state: CharacterState, target: CharacterState, dt, hidden, noise=None, teacher: CharacterState | None = None,
             decode_teacher: bool = True):
        """One frame: returns (next state, new hidden, z).

        dt (B,) frames to go from the current frame; noise (B, 2, e) or None (no noise, as at
        evaluation); teacher: when given (context frames), the LSTM reads ``state`` but the
        returned next state is ``teacher`` (the ground truth), so the warm-up is not rolled out.
        With ``decode_teacher=False`` such a step skips the parse decoder (its outputs would
        be discarded) and returns ``z = None``.
        """
        with record_function("sampler.encoders"):
            h_state, h_target, h_offset, dt, psi = self.encodings(state, target, dt, noise)
        with record_function("sampler.lstm"):
            h, c = self.lstm(torch.cat((h_state, h_target, h_offset), -1), hidden)
        if teacher is not None and not decode_teacher:
            return teacher, (h, c), None
        with record_function("sampler.parse_decoder"):
            out = self.head(self.decoder(h))
            z = None if self.direct else torch.tanh(out[:, : self.latent_size]) * self.cfg.z_scale
            if self.direct:
                pass
            elif self.latent_override == "zeros":
                z = torch.zeros_like(z)
            elif self.latent_override == "prior":
                z = torch.randn_like(z)
            rest = self.out_norm.inverse(out[:, self.latent_size:])
        if teacher is not None:
            return teacher, (h, c), z
        hip_velocity_c, at = rest[:, :3], 3
        upper = None  # a full-body manifold makes the upper body itself
        if self.predicts_upper:
            upper_delta = rest[:, at: at + 6 * self.n_upper].reshape(-1, self.n_upper, 6)
            upper, at = state.rot6[:, self.skeleton.upper] + upper_delta, at + 6 * self.n_upper
        hip_rot6_c = rot.matrix_to_sixd(rotation_to_character(state.hip_rotation, psi)) + rest[:, at: at + 6]
        if self.direct:
            lower_delta = rest[:, at + 6:].reshape(-1, self.n_lower, 6)
            return self.direct_next(state, psi, hip_velocity_c, hip_rot6_c, lower_delta, upper), (h, c), z
        with record_function("sampler.frozen_decoder"):
            nxt = self.manifold.decode_next(state, hip_velocity_c, hip_rot6_c, z, upper)
        return nxt, (h, c), z

    def direct_next(self, state: CharacterState, psi, hip_velocity_c, hip_rot6_c, lower_delta, upper_rot6):
        """RTN's next frame: the predicted hip and rotations, the leg positions by forward
        kinematics of them (hip-relative, world axes, as :class:`CharacterState` holds them)."""
        sk = self.skeleton
        lower_rot6 = state.rot6[:, sk.lower] + lower_delta
        placeholder = torch.zeros_like(state.lower_velocity)
        nxt = advance(state, psi, sk, hip_velocity_c, hip_rot6_c, placeholder, lower_rot6, upper_rot6)
        return with_fk_legs(state, nxt, sk)

    def encodings(self, state: CharacterState, target: CharacterState, dt, noise):
        """The three encodings of a step, ``z_dt`` and ``z_target`` added, with ``dt`` and ``ψ_i``."""
        state_in, target_in, offset_in, psi = self.encoder_inputs(state, target)
        dt = torch.as_tensor(dt, dtype=torch.float32).expand(state_in.shape[0])
        h_state = self.state_encoder(self.state_norm(state_in))
        h_target = self.target_encoder(self.target_norm(target_in))
        h_offset = self.offset_encoder(self.offset_norm(offset_in))
        if self.cfg.time_embedding:
            z_dt = self.time_embedding(dt).to(h_state)
            h_state, h_target, h_offset = h_state + z_dt, h_target + z_dt, h_offset + z_dt
        if noise is not None and self.cfg.target_noise:
            scale = self.noise_scale(dt)[:, None].to(h_state)
            if "target" in self.cfg.noise_on:
                h_target = h_target + scale * noise[:, 0]
            if "offset" in self.cfg.noise_on:
                h_offset = h_offset + scale * noise[:, 1]
        return h_state, h_target, h_offset, dt, psi

    def rollout(self, frames, n_transition: int, target_index: int, noise=None, include_target: bool = True,
                decode_context: bool = True):
        """Warm up on the context frames of ``frames`` (MotionFrames, (B, T, ...)), then
        generate. Frames ``1 .. C-1`` are context (frame 0 only provides the first velocity);
        generation starts from frame ``C - 1`` and produces frames ``C .. C + n - 1`` (and the
        target frame's prediction when ``include_target``). Returns the list of states.
        ``decode_context=False`` skips the parse decoder on the warm-up frames (same result)."""
        C = self.cfg.context_frames
        batch = frames.hip_position.shape[0]
        target = CharacterState.from_frames(frames, target_index)
        hidden = self.initial_hidden(batch, frames.hip_position.device)
        state = CharacterState.from_frames(frames, 1)
        for i in range(1, C - 1):
            state, hidden, _ = self.step(state, target, target_index - i, hidden, noise,
                                         teacher=CharacterState.from_frames(frames, i + 1), decode_teacher=decode_context)
        out = []
        steps = n_transition + (1 if include_target else 0)
        for k in range(steps):
            i = C - 1 + k
            state, hidden, _ = self.step(state, target, target_index - i, hidden, noise)
            out.append(state)
        return out
