"""How well a trained motion manifold reconstructs held-out motion (no plotting here).

The manifold is judged the way it is trained (spec section 2): on 25-frame sequences made by
cutting the test split's 50-frame windows (offset 25) in two. From the ground-truth frame 1
(frame 0 only provides the first velocity, as in training) the decoder is rolled out
autoregressively over frames ``2 .. T-1``, feeding back its own predictions (no teacher
forcing), while the hip follows the ground truth (``v_h^{i+1}`` and ``r_h^{i+1}`` from
:func:`~motion_transition.data.features.next_hip_in_current_axes`). So horizon ``k`` is frame
``1 + k`` and a 25-frame sequence gives horizons ``1 .. 23``.

Two choices of the latent per step are compared with a baseline:

* ``posterior``: ``z`` = the encoder's mean given the ground-truth ``c^i, c^{i+1}`` — how
  well the decoder can reproduce the motion when told which motion it is;
* ``prior``: ``z ~ N(0, I)`` — what the decoder does on its own (a plausible motion, not the
  recorded one, so its error is expected to be larger);
* ``constant_velocity``: each positional leg joint keeps its last ground-truth velocity
  relative to the hip (frame 1 minus frame 0, world axes), the hip given.

Measures: the mean Euclidean error of the hip-relative ``p_L`` (6 joints, cm) per horizon;
the leg bone-length error (cm); the foot skate (paper Eq. 15, cm/frame) of the toes placed at
hip position + ``p_L``, heights taken above the data set's planted toe height (as the
benchmark does); the expert gate over time; the KL of each latent dimension on test steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
import torch

from motion_transition.data.datasets import MotionData
from motion_transition.data.features import MotionFrames, motion_frames, next_hip_in_current_axes
from motion_transition.data.skeleton import Skeleton, forward_kinematics_quat
from motion_transition.evaluation import metrics
from motion_transition.evaluation.benchmark import planted_toe_height
from motion_transition.models.model import CharacterState, MotionManifold

LATENTS = ("posterior", "prior")
METHODS = ("posterior", "prior", "constant_velocity")
# Where the toes sit inside the 6 positional leg joints (knee, foot, toe of each side).
TOES_IN_LOWER_POSITIONS = [2, 5]
# Below this KL (nats, averaged over test steps) a latent dimension carries no information.
COLLAPSED_KL = 0.01
ACTIVE_KL = 0.1   # nats: a latent dimension above it is active


# --- the test sequences ----------------------------------------------------------------------


def manifold_sequences(data: MotionData, split: str = "test", window: int = 50, offset: int = 25,
                       length: int = 25) -> tuple[MotionFrames, np.ndarray]:
    """The split's windows cut into consecutive ``length``-frame sequences, as training does.

    Returns (MotionFrames (N, length, ...), clip index of each sequence (N,)). Features are
    computed on the whole window first, so a second half's contacts and velocities see the
    frame before it, exactly as in :meth:`~motion_transition.training.trainer.Trainer.sample_batch`.
    """
    q, p, clip_of = data.windows(split, window, offset)
    if len(q) == 0:
        raise ValueError(f"{data.name}: no {split} windows of {window} frames")
    frames = motion_frames(q, p, data.skeleton)
    pieces = window // length
    W = q.shape[0]

    def cut(x):
        x = x[:, : pieces * length]
        return x.reshape((W, pieces, length) + x.shape[2:]).reshape((W * pieces, length) + x.shape[2:])

    sequences = MotionFrames(*(cut(getattr(frames, name)) for name in MotionFrames.__dataclass_fields__))
    return sequences, np.repeat(clip_of, pieces)


def _batches(n: int, batch_size: int):
    for start in range(0, n, batch_size):
        yield slice(start, min(n, start + batch_size))


class _evaluating:
    """Eval mode and no gradients for a block, restoring the module's mode afterwards."""

    def __init__(self, module: torch.nn.Module):
        self.module = module

    def __enter__(self):
        self.was_training = self.module.training
        self.no_grad = torch.no_grad()
        self.no_grad.__enter__()
        self.module.eval()

    def __exit__(self, *exc):
        self.module.train(self.was_training)
        self.no_grad.__exit__(*exc)


# --- rollouts --------------------------------------------------------------------------------


@dataclass
class Rollout:
    """Frames ``1 .. T-1`` of rolled-out sequences (index 0 is the given ground truth).

    hip_position (N, T-1, 3) and hip_rotation (N, T-1, 3, 3): the hip (ground truth, up to
    float error); lower_positions (N, T-1, 6, 3): hip-relative world-axis ``p_L``;
    gate (N, T-2, E): the expert weights that produced frames ``2 .. T-1`` (None for the
    baseline).
    """

    hip_position: torch.Tensor
    hip_rotation: torch.Tensor
    lower_positions: torch.Tensor
    gate: torch.Tensor | None = None


def _cat_rollouts(parts: list[Rollout]) -> Rollout:
    gate = None if parts[0].gate is None else torch.cat([r.gate for r in parts])
    return Rollout(torch.cat([r.hip_position for r in parts]), torch.cat([r.hip_rotation for r in parts]),
                   torch.cat([r.lower_positions for r in parts]), gate)


def _rollout_batch(model: MotionManifold, frames: MotionFrames, latent: str, generator) -> Rollout:
    sk = model.skeleton
    T = frames.hip_position.shape[1]
    state = CharacterState.from_frames(frames, 1)
    hips, rotations, lowers, gates = [state.hip_position], [state.hip_rotation], [state.lower_positions], []
    for i in range(1, T - 1):
        true_next = CharacterState.from_frames(frames, i + 1)
        if latent == "posterior":
            cond_true, _ = model.condition(CharacterState.from_frames(frames, i))
            cond_next, _ = model.condition(true_next)
            z, _ = model.encode(cond_true, cond_next)
        else:
            z = torch.randn((state.hip_position.shape[0], model.cfg.latent_size), generator=generator)
        v_h, r6_h = next_hip_in_current_axes(state, true_next, sk)
        state, gate = model.decode_next(state, v_h, r6_h, z, return_gate=True)
        hips.append(state.hip_position)
        rotations.append(state.hip_rotation)
        lowers.append(state.lower_positions)
        gates.append(gate)
    return Rollout(torch.stack(hips, 1), torch.stack(rotations, 1), torch.stack(lowers, 1), torch.stack(gates, 1))


def rollout(model: MotionManifold, sequences: MotionFrames, latent: str = "posterior", seed: int = 0,
            batch_size: int = 512) -> Rollout:
    """Autoregressive decoder rollout of every sequence (see the module docstring).

    latent: ``"posterior"`` (encoder mean on the ground truth) or ``"prior"`` (``z ~ N(0, I)``
    drawn from a generator seeded with ``seed``, so a rollout is reproducible).
    """
    if latent not in LATENTS:
        raise ValueError(f"latent must be one of {LATENTS}, not {latent!r}")
    generator = torch.Generator().manual_seed(seed)
    n = sequences.hip_position.shape[0]
    with _evaluating(model):
        parts = [_rollout_batch(model, sequences[b], latent, generator) for b in _batches(n, batch_size)]
    return _cat_rollouts(parts)


def constant_velocity(sequences: MotionFrames) -> Rollout:
    """The baseline: ``p_L`` of frame ``1 + k`` = ``p_L^1 + k (p_L^1 - p_L^0)``, hip given."""
    p = sequences.lower_positions
    k = torch.arange(p.shape[1] - 1, dtype=p.dtype).view(1, -1, 1, 1)
    lower = p[:, 1:2] + k * (p[:, 1:2] - p[:, 0:1])
    return Rollout(sequences.hip_position[:, 1:], sequences.hip_rotation[:, 1:], lower)


def ground_truth(sequences: MotionFrames) -> Rollout:
    """The recorded frames ``1 .. T-1`` in the form of a :class:`Rollout`."""
    return Rollout(sequences.hip_position[:, 1:], sequences.hip_rotation[:, 1:], sequences.lower_positions[:, 1:])


# --- measures --------------------------------------------------------------------------------


def position_error_per_horizon(pred: Rollout, truth: Rollout) -> np.ndarray:
    """Mean over sequences and the 6 positional leg joints of ``|p̂_L - p_L|`` (cm), per
    horizon ``1 .. T-2`` (H,)."""
    err = torch.linalg.norm(pred.lower_positions - truth.lower_positions, dim=-1).mean(-1)  # (N, T-1)
    return err[:, 1:].mean(0).double().numpy()


LEG_BONES = ("upper_leg-knee L", "knee-foot L", "foot-toe L", "upper_leg-knee R", "knee-foot R", "foot-toe R")


def bone_length_errors(motion: Rollout, skeleton: Skeleton) -> torch.Tensor:
    """``| |p_j - p_parent| - length |`` (cm) of the 6 leg bones below the hip joints,
    (N, T-1, 6) in the order of :data:`LEG_BONES`.

    The upper-leg joints are not predicted: they sit where the (given) hip rotation puts
    them, as in :func:`~motion_transition.training.trainer.bone_loss`.
    """
    lower = skeleton.lower
    offsets = torch.as_tensor(skeleton.offsets, dtype=motion.lower_positions.dtype)
    up_legs = (motion.hip_rotation[..., None, :, :] @ offsets[[lower[0], lower[4]], :, None])[..., 0]  # (N, T, 2, 3)
    p = motion.lower_positions
    starts = torch.stack((up_legs[..., 0, :], p[..., 0, :], p[..., 1, :], up_legs[..., 1, :], p[..., 3, :], p[..., 4, :]), -2)
    lengths = torch.linalg.norm(offsets[[lower[1], lower[2], lower[3], lower[5], lower[6], lower[7]]], dim=-1)
    return (torch.linalg.norm(p - starts, dim=-1) - lengths).abs()


def mean_bone_error(motion: Rollout, skeleton: Skeleton) -> float:
    """Bone-length error (cm) averaged over sequences, predicted frames and leg bones."""
    return float(bone_length_errors(motion, skeleton)[:, 1:].mean())


def toe_positions(motion: Rollout) -> torch.Tensor:
    """Global toe positions (N, T-1, 2, 3): hip position + hip-relative ``p_L`` of the toes."""
    return motion.hip_position[..., None, :] + motion.lower_positions[..., TOES_IN_LOWER_POSITIONS, :]


def foot_skate(motion: Rollout, toe_height: float) -> float:
    """Paper Eq. 15 (cm/frame) on the toes of frames ``2 .. T-1`` (frame 1 is their previous
    frame), heights measured above ``toe_height``."""
    toes = toe_positions(motion).double().numpy().copy()
    toes[..., 1] -= toe_height
    return metrics.foot_skate(toes, foot_joints=[0, 1])


def toe_ground_height(data: MotionData, window: int = 50, offset: int = 20, batch_size: int = 2048) -> float:
    """The data set's planted toe height (cm) from the training windows, as the benchmark's
    :func:`~motion_transition.evaluation.benchmark.load_benchmark` measures it (turning and centring the
    windows changes no height, so they are used as they are). Batched to bound memory."""
    q, p, _ = data.windows("train", window, offset)
    if len(q) == 0:
        raise ValueError(f"{data.name}: no training windows of {window} frames")
    sk = data.skeleton
    toes = []
    for b in _batches(len(q), batch_size):
        _, positions = forward_kinematics_quat(q[b].double(), p[b].double(), sk.offsets, sk.parents)
        toes.append(positions[..., sk.toes, :])
    # planted_toe_height indexes joints by skeleton.toes: hand it the toes alone.
    return planted_toe_height(torch.cat(toes).numpy(), SimpleNamespace(toes=[0, 1]))


def kl_per_dimension(model: MotionManifold, sequences: MotionFrames, batch_size: int = 512) -> np.ndarray:
    """``-0.5 (1 + σ - μ² - e^σ)`` of each latent dimension, averaged over every ground-truth
    step ``(c^i, c^{i+1})``, ``i = 1 .. T-2``, of the sequences (latent,)."""
    n, T = sequences.hip_position.shape[:2]
    total = torch.zeros(model.cfg.latent_size, dtype=torch.float64)
    count = 0
    with _evaluating(model):
        for b in _batches(n, batch_size):
            frames = sequences[b]
            for i in range(1, T - 1):
                cond, _ = model.condition(CharacterState.from_frames(frames, i))
                cond_next, _ = model.condition(CharacterState.from_frames(frames, i + 1))
                mu, logvar = model.encode(cond, cond_next)
                kl = -0.5 * (1 + logvar - mu.pow(2) - logvar.exp())
                total += kl.double().sum(0)
                count += kl.shape[0]
    return (total / max(1, count)).numpy()


def gate_weights(model: MotionManifold, sequences: MotionFrames, index) -> np.ndarray:
    """Expert weights (n, T-2, E) along the posterior rollout of the sequences ``index``."""
    index = torch.as_tensor(np.atleast_1d(index))
    return rollout(model, sequences[index], "posterior").gate.double().numpy()


def gate_usage(gate: np.ndarray) -> dict[str, np.ndarray]:
    """Per expert (E,): the share of steps it leads (largest weight) and its mean weight."""
    gate = np.asarray(gate).reshape(-1, np.asarray(gate).shape[-1])
    lead = np.bincount(gate.argmax(-1), minlength=gate.shape[-1]) / max(1, len(gate))
    return {"lead_fraction": lead, "mean_weight": gate.mean(0)}


def global_positions(sequences: MotionFrames, motion: Rollout, index: int, skeleton: Skeleton) -> np.ndarray:
    """Global joint positions (T-1, J, 3) of sequence ``index`` for an animation: the recorded
    body (hip, upper legs, upper body) with the positional leg joints taken from ``motion``
    (ground-truth hip position + its ``p_L``)."""
    positions = sequences.positions[index, 1:].clone()
    positions[:, skeleton.lower_positional] = sequences.hip_position[index, 1:, None] + motion.lower_positions[index]
    return positions.double().numpy()


# --- everything at once ----------------------------------------------------------------------


@dataclass
class ManifoldEvaluation:
    """The measures of :func:`evaluate_manifold`; arrays are NumPy, lengths in cm."""

    horizons: np.ndarray                        # (H,) 1 .. T-2
    position_error: dict[str, np.ndarray]       # method -> (H,) cm
    bone_error: dict[str, float]                # method or "ground_truth" -> cm
    foot_skate: dict[str, float]                # method or "ground_truth" -> cm/frame
    kl_per_dim: np.ndarray                      # (latent,)
    gate: np.ndarray                            # (N, H, E) along the posterior rollouts
    toe_height: float
    num_sequences: int
    sequences: MotionFrames = field(repr=False)
    clip_of: np.ndarray = field(repr=False)
    rollouts: dict[str, Rollout] = field(repr=False)

    def horizon_table(self):
        """A pandas table: one row per horizon, one column per method (cm)."""
        import pandas as pd

        table = pd.DataFrame({m: self.position_error[m] for m in METHODS}, index=pd.Index(self.horizons, name="horizon"))
        return table

    def beats_baseline(self, method: str = "posterior", baseline: str = "constant_velocity", first: int = 1) -> dict:
        """Whether ``method``'s error is below ``baseline``'s at every horizon from ``first``;
        ``{"all": bool, "horizons_not": [...], "from": first, "to": last}``."""
        keep = self.horizons >= first
        worse = self.horizons[keep][self.position_error[method][keep] >= self.position_error[baseline][keep]]
        return {"all": bool(len(worse) == 0), "horizons_not": worse.tolist(), "from": int(first),
                "to": int(self.horizons.max())}

    def collapsed_dimensions(self, threshold: float = COLLAPSED_KL) -> list[int]:
        return [int(d) for d in np.flatnonzero(self.kl_per_dim < threshold)]

    def active_dimensions(self, threshold: float = ACTIVE_KL) -> list[int]:
        """The latent dimensions that carry more than ``threshold`` nats (0.1: the usual
        "active unit" cut of Burda et al. 2016 is on variance; this is its KL counterpart)."""
        return [int(d) for d in np.flatnonzero(self.kl_per_dim > threshold)]

    def summary(self) -> dict:
        """JSON-friendly headline numbers."""
        return {
            "num_sequences": self.num_sequences,
            "horizons": [int(self.horizons.min()), int(self.horizons.max())],
            "position_error_cm": {m: {"mean": float(e.mean()), "first": float(e[0]), "last": float(e[-1])}
                                  for m, e in self.position_error.items()},
            "bone_error_cm": dict(self.bone_error),
            "foot_skate_cm_per_frame": dict(self.foot_skate),
            "toe_height_cm": self.toe_height,
            "kl_total": float(self.kl_per_dim.sum()),
            "collapsed_dimensions": self.collapsed_dimensions(),
            "active_dimensions": self.active_dimensions(),
            "expert_lead_fraction": gate_usage(self.gate)["lead_fraction"].tolist(),
        }


def evaluate_manifold(model: MotionManifold, data: MotionData, split: str = "test", window: int = 50,
                      offset: int = 25, length: int = 25, toe_height: float | None = None, seed: int = 0,
                      batch_size: int = 512) -> ManifoldEvaluation:
    """Roll the manifold out on ``split``'s sequences and compute every measure of the module.

    ``toe_height`` defaults to :func:`toe_ground_height` of ``data`` (pass it to evaluate
    several checkpoints without recomputing it); ``seed`` seeds the prior's draws.
    """
    sequences, clip_of = manifold_sequences(data, split, window, offset, length)
    if toe_height is None:
        toe_height = toe_ground_height(data)
    sk = model.skeleton
    truth = ground_truth(sequences)
    motions = {"posterior": rollout(model, sequences, "posterior", seed, batch_size),
               "prior": rollout(model, sequences, "prior", seed, batch_size),
               "constant_velocity": constant_velocity(sequences)}
    horizons = np.arange(1, length - 1)
    return ManifoldEvaluation(
        horizons=horizons,
        position_error={m: position_error_per_horizon(r, truth) for m, r in motions.items()},
        bone_error={"ground_truth": mean_bone_error(truth, sk), **{m: mean_bone_error(r, sk) for m, r in motions.items()}},
        foot_skate={"ground_truth": foot_skate(truth, toe_height), **{m: foot_skate(r, toe_height) for m, r in motions.items()}},
        kl_per_dim=kl_per_dimension(model, sequences, batch_size),
        gate=motions["posterior"].gate.double().numpy(),
        toe_height=float(toe_height),
        num_sequences=int(sequences.hip_position.shape[0]),
        sequences=sequences,
        clip_of=clip_of,
        rollouts=motions,
    )
