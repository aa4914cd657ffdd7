"""One training loop for the manifold and the sampler.

A run is a :class:`TrainConfig` (a dataclass; seeded); it logs every loss term, the learning
rate and the scheduled-sampling probability to ``<run_dir>/log.csv``, writes checkpoints
atomically (config, step, stage, optimiser and RNG states, loss scales, data statistics live
in the model's buffers) and resumes exactly from the last one. A wall-clock budget
(``max_minutes``) ends a run cleanly with a checkpoint; a non-finite loss stops it with a
message and leaves the last good checkpoint untouched.

Schedules (spec sections 2 and 3), with the paper's values as defaults where it gives them:

* manifold stage 1: ``L_rec + L_kl``; AMSGrad β = (0.5, 0.9); learning rate ``lr`` falling
  linearly to ``lr_final`` over the stage; scheduled sampling probability 0 for
  ``ss_epochs`` epochs then rising linearly to 1 over ``ss_epochs`` more.
* manifold stage 2: adds ``L_foot + L_bone``; learning rate warms up from 0 over
  ``warmup_epochs`` then falls at the stage-1 rate.
* sampler: ``L_rot + L_leg + 0.5 L_pos,rot + 0.5 L_bone + 0.5 L_foot``; AMSGrad, ``lr`` 1e-3;
  a transition length drawn from ``[min_transition, max_transition]`` every step.

Each loss term is divided by its value for the untrained network on a fixed batch (the paper's
normalisation for the manifold, used here for the sampler too: an **[open]** choice that keeps
centimetres and 6-D differences on one scale).

Speed (the paper trains on a GPU at batch 32; this study mostly has two CPU cores):

* ``threads``: torch intra-op threads of the run (both cores for one run);
* ``precision``: ``"auto"`` autocasts the matrix products to bfloat16 where the hardware
  multiplies it natively (CUDA; CPUs with AMX or AVX512-BF16), float32 elsewhere; weights
  and optimiser state stay float32 (:mod:`motion_transition.hardware`);
* ``lr_batch_rule``: how the learning rate follows a batch larger than the paper's, by
  ``(batch_size / lr_reference_batch) ** power`` with power 1/2 for ``"sqrt"`` (the square-root
  rule for Adam-type optimisers, Malladi et al. 2022) and 1 for ``"linear"``;
* ``fused_step``: the sampler skips its parse decoder on the teacher-forced context frames
  (their outputs are discarded) and computes its five loss terms once over all generated
  frames instead of frame by frame; ``False`` is the original loop, kept as the benchmark's
  reference;
* ``device``: ``"auto"`` is CUDA when present. Under ``torchrun`` (``WORLD_SIZE`` > 1) the run
  is data-parallel (DDP; NCCL on GPUs, gloo on CPUs): every rank draws the same global batch
  and trains on its share of the rows, so N ranks compute what one process computes on the
  whole batch; rank 0 writes the checkpoints and the log.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import random
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.profiler import record_function

from . import atomic, hardware
from . import rotations as rot
from .checkpoints import load_manifold, record_release
from .datasets import SPLITS, MotionData, load_motion_data, select_split
from .features import (MotionFrames, heading, motion_frames, next_hip_in_current_axes, rotation_to_character,
                       to_character)
from .mirror import mirror_motion
from .model import (CharacterState, ManifoldConfig, MotionManifold, SamplerConfig, TransitionSampler, blend_states,
                    condition_inputs, state_positions)
from .skeleton import Skeleton

PAPER_MANIFOLD_ITERATIONS = 50_000   # the stage-1 learning-rate decay horizon of the paper
PAPER_SAMPLER_ITERATIONS = 300_000
LR_BATCH_POWER = {"none": 0.0, "sqrt": 0.5, "linear": 1.0}
CENTIMETRES_PER_METRE = 100.0


class TrainingError(RuntimeError):
    """Training cannot go on (non-finite loss, incompatible checkpoint, ...)."""


@dataclass
class TrainConfig:
    kind: str = "manifold"            # "manifold" | "sampler"
    dataset: str = "synthetic"
    data_path: str = "build/synthetic"
    run_dir: str = "build/runs/manifold"
    seed: int = 0
    batch_size: int = 32
    window: int = 50                  # [paper] training windows of 50 frames ...
    window_offset: int = 25           # ... overlapping by 25
    # manifold
    stage1_iterations: int = 2000
    stage2_iterations: int = 1000
    ss_epochs: float = 5.0            # [paper] k = 5 on LaFAN1
    warmup_epochs: float = 10.0       # [paper]
    sequence_length: int = 25         # [paper] each window split into two 25-frame rollouts
    # The paper divides every term by its untrained value. An untrained encoder outputs mu ~ 0
    # and log-variance ~ 0, so L_kl's value is small (0.44 nats on Bandai-Namco-2), which makes
    # every nat of information in z expensive next to the normalised L_rec: the posterior of
    # the first committed run collapsed (all 32 dimensions). So by default L_kl is the KL in
    # nats per latent dimension, not divided by its untrained value (kl_normalisation
    # "per_dimension"; "untrained" is the paper's rule), and each dimension's batch-mean KL
    # below kl_free_bits nats costs nothing (free bits, Kingma et al. 2016), so no dimension is
    # pushed to zero information. kl_weight scales the term (a beta-VAE weight).
    kl_weight: float = 1.0
    kl_normalisation: str = "per_dimension"   # "per_dimension" | "untrained" (the paper's)
    kl_free_bits: float = 0.25                # nats per latent dimension; 0 = none
    # Left-right mirror images of the training windows are added to them (mirror.py).
    mirror: bool = True
    # "standard", or "heldout-content": train without the classes of datasets.HELDOUT_CONTENT.
    split: str = "standard"
    # sampler
    iterations: int = 2000
    manifold_checkpoint: str = ""
    min_transition: int = 5           # [paper]
    max_transition: int = 30          # [paper]
    # The sampler's terms in SI units (positions in metres, 6-D rotation differences as they
    # are) under the paper's weights, so that "0.5 L_pos,rot" means half of the rotation term's
    # weight. "untrained" divides each term by its untrained value instead (the first recipe:
    # there the rotation term effectively weighed ~190x the FK position term).
    loss_units: str = "si"            # "si" | "untrained"
    # optimiser
    lr: float = 1e-4                  # [paper] 1e-4 for the manifold, 1e-3 for the sampler
    lr_final: float = 1e-5            # [paper] manifold; the sampler keeps lr constant when equal
    betas: tuple = (0.5, 0.9)         # [paper] manifold; (0.9, 0.999) for the sampler (not stated)
    # bookkeeping
    max_minutes: float = 0.0          # 0 = no wall-clock budget
    stop_at_step: int = 0             # > 0: pause (checkpoint and return) on reaching this step
    checkpoint_every: int = 200
    log_every: int = 10
    threads: int = 0                  # torch threads; 0 = leave as is
    progress: bool = True
    # speed (module docstring)
    device: str = "auto"              # "auto" (CUDA when present), "cpu", "cuda", "cuda:1", ...
    precision: str = "auto"           # "auto" | "float32" | "bfloat16" (autocast of the products)
    lr_batch_rule: str = "none"       # "none" | "sqrt" | "linear"
    lr_reference_batch: int = 32      # [paper] the batch size at which ``lr`` is the paper's
    fused_step: bool = True
    model: dict = field(default_factory=dict)  # ManifoldConfig / SamplerConfig fields

    def model_config(self):
        cls = ManifoldConfig if self.kind == "manifold" else SamplerConfig
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(self.model) - known
        if unknown:
            raise TrainingError(f"unknown {cls.__name__} fields: {', '.join(sorted(unknown))}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in self.model.items()})


# --- data ------------------------------------------------------------------------------------


def training_frames(data: MotionData, window: int, offset: int, mirror: bool = False) -> MotionFrames:
    """The training windows as :class:`MotionFrames`, followed by their mirror images when ``mirror``."""
    q, p, _ = data.windows("train", window, offset)
    if len(q) == 0:
        raise TrainingError(f"{data.name}: no training windows of {window} frames")
    if mirror:
        mq, mp = mirror_motion(q, p, data.skeleton)
        q, p = np.concatenate((q, mq)), np.concatenate((p, mp))
    return motion_frames(q, p, data.skeleton)


def states_at(frames: MotionFrames, t, w=None) -> CharacterState:
    """Ground-truth states at time indices ``t`` (>= 1; frame ``t - 1`` gives the velocities).

    With ``w`` (window index per element, same shape as ``t``) one state per (w, t) pair;
    without it, every window at every ``t``, flattened to one batch (windows first).
    """
    if w is None:
        def pick(x, i):
            return x[:, i].flatten(0, 1)
    else:
        def pick(x, i):
            return x[w, i]
    f = frames
    return CharacterState(pick(f.hip_position, t), pick(f.hip_rotation, t), pick(f.rot6, t), pick(f.lower_positions, t),
                          pick(f.hip_position, t) - pick(f.hip_position, t - 1),
                          pick(f.lower_positions, t) - pick(f.lower_positions, t - 1))


def manifold_statistics(model: MotionManifold, frames: MotionFrames):
    """Set the manifold's z-scoring buffers from ground-truth steps of the training windows."""
    sk = model.skeleton
    with torch.no_grad():
        T = frames.hip_position.shape[1]
        cur = states_at(frames, torch.arange(1, T - 1))
        nxt = states_at(frames, torch.arange(2, T))
        cond, psi = condition_inputs(cur, sk)
        v_h, _ = next_hip_in_current_axes(cur, nxt, sk)
        v_l = to_character(nxt.lower_velocity, psi).flatten(1)
        dr = (nxt.rot6[:, sk.lower] - cur.rot6[:, sk.lower]).flatten(1)
        out = torch.cat((v_l, dr), -1)
        model.cond_norm.set(cond.mean(0), cond.std(0))
        model.hip_velocity_norm.set(v_h.mean(0), v_h.std(0))
        model.out_norm.set(out.mean(0), out.std(0))


def sampler_statistics(model: TransitionSampler, frames: MotionFrames, generator: torch.Generator, max_gap: int,
                       samples: int = 20000):
    """Set the sampler's z-scoring buffers from random (frame, target) pairs of the training windows."""
    sk = model.skeleton
    W, T = frames.hip_position.shape[:2]
    with torch.no_grad():
        w = torch.randint(0, W, (samples,), generator=generator)
        i = torch.randint(1, max(2, T - max_gap), (samples,), generator=generator)
        gap = torch.randint(1, max_gap + 1, (samples,), generator=generator)
        t = (i + gap).clamp(max=T - 1)

        cur, tgt, nxt = states_at(frames, i, w), states_at(frames, t, w), states_at(frames, (i + 1).clamp(max=T - 1), w)
        psi = heading(cur.hip_rotation, sk)
        p_l = to_character(cur.lower_positions, psi).flatten(1)
        model.lower_position_norm.set(p_l.mean(0), p_l.std(0))
        s, g, o, _ = model.encoder_inputs(cur, tgt)
        model.state_norm.set(s.mean(0), s.std(0))
        model.target_norm.set(g.mean(0), g.std(0))
        model.offset_norm.set(o.mean(0), o.std(0))
        v_h, r6_next = next_hip_in_current_axes(cur, nxt, sk)
        r6_cur = rot.matrix_to_sixd(rotation_to_character(cur.hip_rotation, psi))
        du = (nxt.rot6[:, sk.upper] - cur.rot6[:, sk.upper]).flatten(1)
        out = torch.cat((v_h, du, r6_next - r6_cur), -1)
        model.out_norm.set(out.mean(0), out.std(0))


# --- losses ----------------------------------------------------------------------------------


def bone_loss(pred: CharacterState, true_hip_rotation, skeleton: Skeleton):
    """``| |p_j - p_k| - bone length |`` over the leg bones (upper leg -> knee -> foot -> toe)."""
    lower = skeleton.lower
    offsets = torch.as_tensor(skeleton.offsets, dtype=pred.lower_positions.dtype, device=pred.lower_positions.device)
    up_legs = (true_hip_rotation[:, None] @ offsets[[lower[0], lower[4]], :, None])[..., 0]    # (B, 2, 3)
    p = pred.lower_positions
    chains = [(up_legs[:, 0], p[:, 0]), (p[:, 0], p[:, 1]), (p[:, 1], p[:, 2]),
              (up_legs[:, 1], p[:, 3]), (p[:, 3], p[:, 4]), (p[:, 4], p[:, 5])]
    lengths = torch.linalg.norm(offsets[[lower[1], lower[2], lower[3], lower[5], lower[6], lower[7]]], dim=-1)
    err = [torch.abs(torch.linalg.norm(a - b, dim=-1) - lengths[k]) for k, (a, b) in enumerate(chains)]
    return torch.stack(err, -1).mean()


FEET_IN_LOWER_POSITIONS = [1, 2, 4, 5]  # foot, toe of each side inside lower_positional


def foot_loss(pred: CharacterState, contacts, contact_count=None):
    """Mean ground speed ``|v_L + v_h|`` of the feet that the ground truth has in contact.

    ``contact_count`` replaces ``contacts.sum()`` as the divisor: a data-parallel rank passes
    the whole batch's count over the number of ranks, so the ranks' mean is the batch's mean.
    """
    count = contacts.sum() if contact_count is None else contact_count
    return (foot_ground_speed(pred) * contacts).sum() / count.clamp_min(1.0)


def foot_ground_speed(pred: CharacterState):
    """Ground speed ``|v_L + v_h|`` (B, 4) of the foot and toe joints of a state (cm/frame)."""
    return torch.linalg.norm(pred.lower_velocity[:, FEET_IN_LOWER_POSITIONS] + pred.hip_velocity[:, None], dim=-1)


def stack_states(states) -> CharacterState:
    """Frames of a rollout, a list of S states of B characters, as one state of S*B (frames first)."""
    return CharacterState(*(torch.cat([getattr(s, f.name) for s in states]) for f in dataclasses.fields(CharacterState)))


def kl_per_dimension(mu, logvar):
    """KL(q(z|x) || N(0, I)) of each latent dimension, averaged over the batch: (..., B, L) -> (L,)."""
    return (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).flatten(0, -2).mean(0)


def kl_loss(mu, logvar, normalisation: str = "untrained", free_bits: float = 0.0):
    """The KL term: summed over the latent dimensions (``"untrained"``, the paper's form, whose
    scale the trainer then divides by), or averaged over them (``"per_dimension"``, nats per
    dimension). With ``free_bits`` each dimension's batch-mean KL counts as at least that much,
    so its gradient is zero below it."""
    per_dim = kl_per_dimension(mu, logvar)
    if free_bits > 0:
        per_dim = per_dim.clamp_min(free_bits)
    if normalisation == "per_dimension":
        return per_dim.mean()
    if normalisation == "untrained":
        return per_dim.sum()
    raise ValueError(f"kl_normalisation must be 'per_dimension' or 'untrained', not {normalisation!r}")


# --- the trainer -----------------------------------------------------------------------------


def init_distributed(device: str = "auto") -> tuple[int, int]:
    """(rank, world size): joins the process group that ``torchrun`` describes in the
    environment (NCCL when the run is on CUDA, gloo otherwise); (0, 1) without one."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1
    backend = "nccl" if hardware.resolve_device(device).type == "cuda" else "gloo"
    dist.init_process_group(backend=backend)
    return dist.get_rank(), dist.get_world_size()


class _Objective(torch.nn.Module):
    """The loss terms of one batch as a module call, so that DDP can wrap it."""

    def __init__(self, trainer: "Trainer"):
        super().__init__()
        self.model = trainer.model
        self._trainer = [trainer]  # a list, so the trainer is not registered as a submodule

    def forward(self, batch, n, stage: int, sampling_probability: float, generator):
        return self._trainer[0].raw_losses(batch, n, stage, sampling_probability, generator)


class Trainer:
    """Trains one run; :meth:`run` resumes from ``run_dir/checkpoint.pt`` when it exists."""

    def __init__(self, config: TrainConfig, data: MotionData | None = None):
        self.config = config
        if config.threads:
            torch.set_num_threads(config.threads)
        if config.lr_batch_rule not in LR_BATCH_POWER:
            raise TrainingError(f"lr_batch_rule must be one of {', '.join(LR_BATCH_POWER)}, not {config.lr_batch_rule!r}")
        self.rank, self.world = init_distributed(config.device)
        if config.batch_size % self.world:
            raise TrainingError(f"batch_size {config.batch_size} does not split evenly over {self.world} ranks")
        self.device = hardware.resolve_device(config.device)
        if self.device.type == "cuda" and self.world > 1:
            self.device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", self.rank)))
            torch.cuda.set_device(self.device)
        self.precision = hardware.resolve_precision(config.precision, self.device)
        self.run_dir = Path(config.run_dir)
        self.checkpoint_path = self.run_dir / "checkpoint.pt"
        self.log_path = self.run_dir / "log.csv"
        self.data = data or load_motion_data(config.dataset, config.data_path)
        if config.split not in SPLITS:
            raise TrainingError(f"split must be one of {', '.join(SPLITS)}, not {config.split!r}")
        self.data = select_split(self.data, config.split)
        self.skeleton = self.data.skeleton
        self.frames = training_frames(self.data, config.window, config.window_offset, config.mirror).to(self.device)
        self._seed_everything(config.seed)
        self.generator = torch.Generator().manual_seed(config.seed)
        self.model = self._build_model().to(self.device)
        self.objective = _Objective(self)
        if self.world > 1:
            self.objective = torch.nn.parallel.DistributedDataParallel(self.objective, broadcast_buffers=False)
        self.optimizer = torch.optim.Adam([p for p in self.model.parameters() if p.requires_grad], lr=config.lr,
                                          betas=tuple(config.betas), amsgrad=True)
        self.lr_factor = (config.batch_size / config.lr_reference_batch) ** LR_BATCH_POWER[config.lr_batch_rule]
        self.step, self.stage, self.elapsed = 0, 1, 0.0
        self.loss_scales: dict[str, float] = {}
        self.contact_counts = None
        self.last_terms: dict[str, float] = {}

    @property
    def is_main(self) -> bool:
        """The rank that writes checkpoints and logs (the only one outside data-parallel runs)."""
        return self.rank == 0

    def autocast(self):
        """bfloat16 autocast of the products when the run's precision is bfloat16, else nothing."""
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.precision == "bfloat16")

    # --- this rank's share of a batch ---

    def rows(self, x):
        """This rank's rows of a tensor over the whole batch (all of it outside data-parallel runs)."""
        if self.world == 1:
            return x
        share = x.shape[0] // self.world
        return x[self.rank * share:(self.rank + 1) * share]

    def randn(self, *shape_after_batch, generator):
        """Normal draws for the whole batch, of which this rank keeps its rows, on the run's device."""
        return self.rows(torch.randn((self.config.batch_size, *shape_after_batch), generator=generator)).to(self.device)

    def rand(self, generator):
        """One uniform draw per batch element (this rank's rows), on the run's device."""
        return self.rows(torch.rand(self.config.batch_size, generator=generator)).to(self.device)

    # --- construction ---

    @staticmethod
    def _seed_everything(seed: int):
        random.seed(seed)
        np.random.seed(seed)
        torch.manual_seed(seed)

    def _build_model(self):
        cfg = self.config
        # On the run's device before the statistics, which run the model's own z-scorings.
        if cfg.kind == "manifold":
            model = MotionManifold(self.skeleton, cfg.model_config()).to(self.device)
            manifold_statistics(model, self.frames)
            return model
        if not cfg.manifold_checkpoint:
            raise TrainingError("a sampler run needs manifold_checkpoint (a trained manifold)")
        manifold = load_manifold(cfg.manifold_checkpoint)
        if not manifold.skeleton.same_hierarchy(self.skeleton):
            raise TrainingError(f"{cfg.manifold_checkpoint}: trained on another skeleton than {cfg.dataset}'s")
        model = TransitionSampler(self.skeleton, manifold, cfg.model_config()).to(self.device)
        sampler_statistics(model, self.frames, torch.Generator().manual_seed(cfg.seed + 1), cfg.max_transition + 1)
        return model

    # --- schedules ---

    @property
    def iterations_per_epoch(self) -> float:
        windows = self.frames.hip_position.shape[0]
        per_window = 2 if self.config.kind == "manifold" else 1
        return max(1.0, windows * per_window / self.config.batch_size)

    @property
    def total_iterations(self) -> int:
        cfg = self.config
        return cfg.stage1_iterations + cfg.stage2_iterations if cfg.kind == "manifold" else cfg.iterations

    def stage_of(self, step: int) -> int:
        if self.config.kind == "manifold" and step >= self.config.stage1_iterations:
            return 2
        return 1

    def learning_rate(self, step: int) -> float:
        """The schedule of the module docstring, times ``lr_factor`` (the batch-size rule)."""
        return self.lr_factor * self._scheduled_rate(step)

    def _scheduled_rate(self, step: int) -> float:
        cfg = self.config
        if cfg.kind == "sampler":
            frac = step / max(1, cfg.iterations)
            return cfg.lr + (cfg.lr_final - cfg.lr) * frac
        decay_per_step = (cfg.lr - cfg.lr_final) / max(1, cfg.stage1_iterations)
        if step < cfg.stage1_iterations:
            return cfg.lr - decay_per_step * step
        k = step - cfg.stage1_iterations
        warmup = cfg.warmup_epochs * self.iterations_per_epoch
        if k < warmup:
            return cfg.lr * min(1.0, (k + 1) / warmup)
        return max(cfg.lr_final, cfg.lr - decay_per_step * (k - warmup))

    def sampling_probability(self, step: int) -> float:
        """Scheduled sampling: 0 for ``ss_epochs`` epochs, then linearly to 1 over as many."""
        if self.config.kind != "manifold":
            return 1.0
        epoch = step / self.iterations_per_epoch
        k = self.config.ss_epochs
        if k <= 0:
            return 1.0
        return float(min(1.0, max(0.0, (epoch - k) / k)))

    # --- batches and losses ---

    def sample_batch(self, generator: torch.Generator):
        """(frames (B/ranks, T, ...) of this rank, transition length or None for the manifold).

        Every rank draws the whole batch from the same generator and keeps its rows; the
        whole batch's contacts per frame, over the number of ranks, go to ``contact_counts``
        (the foot loss divides by them).
        """
        cfg = self.config
        W, T = self.frames.hip_position.shape[:2]
        w = torch.randint(0, W, (cfg.batch_size,), generator=generator)
        if cfg.kind == "manifold":
            half = torch.randint(0, 2, (cfg.batch_size,), generator=generator)
            start = half * cfg.sequence_length
            t = start[:, None] + torch.arange(cfg.sequence_length)
            n = None
        else:
            n = int(torch.randint(cfg.min_transition, cfg.max_transition + 1, (1,), generator=generator))
            length = self.model.cfg.context_frames + n + 1
            start = torch.randint(0, T - length + 1, (cfg.batch_size,), generator=generator)
            t = start[:, None] + torch.arange(length)
        if self.world > 1:
            self.contact_counts = self.frames.contacts[w[:, None], t].sum(dim=(0, 2)) / self.world
        w, t = self.rows(w), self.rows(t)
        return self.frames_at(w, t), n

    def frames_at(self, w, t) -> MotionFrames:
        f = self.frames
        return MotionFrames(*(getattr(f, name)[w[:, None], t] for name in MotionFrames.__dataclass_fields__))

    def contact_count(self, frame):
        """The foot loss's divisor at ``frame`` (an index or a slice of the batch's frames)."""
        return None if self.contact_counts is None else self.contact_counts[frame].sum()

    def raw_losses(self, batch, n, stage: int, sampling_probability: float, generator: torch.Generator):
        if self.config.kind == "manifold":
            return self._manifold_losses(batch, stage, sampling_probability, generator)
        return self._sampler_losses(batch, n, generator)

    def _manifold_losses(self, frames: MotionFrames, stage: int, p: float, generator):
        model, sk = self.model, self.skeleton
        T = frames.hip_position.shape[1]
        state = CharacterState.from_frames(frames, 1)
        terms = {"rec": 0.0, "kl": 0.0, "foot": 0.0, "bone": 0.0}
        steps = T - 2
        cfg = self.config
        B = frames.hip_position.shape[0]
        # The ground truth's c^{i+1} of every step in one call (windows first, frames 1 .. T-1).
        truth_conditions = condition_inputs(states_at(frames, torch.arange(1, T)), sk)[0].view(B, T - 1, -1)
        for i in range(1, T - 1):
            true_next = CharacterState.from_frames(frames, i + 1)
            # The encoder sees the c^i the decoder is given: under scheduled sampling, the fed-back frame.
            condition = condition_inputs(state, sk)
            mu, logvar = model.encode(condition[0], truth_conditions[:, i])
            z = mu + self.randn(mu.shape[-1], generator=generator).to(mu.dtype) * torch.exp(0.5 * logvar)
            v_h, r6_h = next_hip_in_current_axes(state, true_next, sk)
            pred = model.decode_next(state, v_h, r6_h, z, condition=condition)
            rec = (pred.lower_positions - true_next.lower_positions).pow(2).mean() + \
                  (pred.rot6[:, sk.lower] - true_next.rot6[:, sk.lower]).pow(2).mean()
            terms["rec"] = terms["rec"] + rec / steps
            terms["kl"] = terms["kl"] + kl_loss(mu, logvar, cfg.kl_normalisation, cfg.kl_free_bits) / steps
            if stage >= 2 or not self.loss_scales:
                terms["foot"] = terms["foot"] + foot_loss(pred, frames.contacts[:, i + 1], self.contact_count(i + 1)) / steps
                terms["bone"] = terms["bone"] + bone_loss(pred, true_next.hip_rotation, sk) / steps
            use_pred = self.rand(generator) < p
            state = blend_states(pred, true_next, use_pred)
        if stage < 2 and self.loss_scales:
            terms.pop("foot"), terms.pop("bone")
        return terms

    def _sampler_losses(self, frames: MotionFrames, n: int, generator):
        model, sk = self.model, self.skeleton
        C = model.cfg.context_frames
        target_index = C + n
        noise = None
        if model.cfg.target_noise:
            noise = self.randn(2, model.cfg.encoding_size, generator=generator) * model.cfg.target_noise_std
        states = model.rollout(frames, n, target_index, noise=noise, include_target=True,
                               decode_context=not self.config.fused_step)
        if self.config.fused_step:
            with record_function("train.losses"):
                return self._sampler_terms_stacked(states, frames, C)
        terms = {"rot": 0.0, "leg": 0.0, "pos": 0.0, "bone": 0.0, "foot": 0.0}
        for k, pred in enumerate(states):
            i = C + k
            true = CharacterState.from_frames(frames, i)
            terms["rot"] = terms["rot"] + ((pred.rot6[:, sk.lower] - true.rot6[:, sk.lower]).abs().mean()
                                           + (pred.rot6[:, sk.upper] - true.rot6[:, sk.upper]).abs().mean())
            terms["leg"] = terms["leg"] + (pred.lower_positions - true.lower_positions).abs().mean()
            terms["pos"] = terms["pos"] + (state_positions(pred, sk) - frames.positions[:, i]).abs().mean()
            terms["bone"] = terms["bone"] + bone_loss(pred, pred.hip_rotation, sk)
            terms["foot"] = terms["foot"] + foot_loss(pred, frames.contacts[:, i], self.contact_count(i))
        return {k: v / len(states) for k, v in terms.items()}

    def _fk(self, state: CharacterState):
        with record_function("train.fk"):
            return state_positions(state, self.skeleton)

    def _sampler_terms_stacked(self, states, frames: MotionFrames, first: int):
        """The five terms of the per-frame loop above, each computed once over all S generated
        frames (one FK, one bone and one foot evaluation): the same means, other summation order."""
        sk = self.skeleton
        S, B = len(states), states[0].hip_position.shape[0]
        pred = stack_states(states)
        frame_range = slice(first, first + S)

        def truth(x):
            return x[:, frame_range].transpose(0, 1).flatten(0, 1)   # (B, S, ...) -> (S*B, ...)

        rot6, lower, positions = truth(frames.rot6), truth(frames.lower_positions), truth(frames.positions)
        contacts = truth(frames.contacts)
        skating = (foot_ground_speed(pred) * contacts).view(S, B, -1).sum(dim=(1, 2))
        counts = contacts.view(S, B, -1).sum(dim=(1, 2)) if self.contact_counts is None \
            else self.contact_counts[frame_range]
        return {
            "rot": (pred.rot6[:, sk.lower] - rot6[:, sk.lower]).abs().mean()
                   + (pred.rot6[:, sk.upper] - rot6[:, sk.upper]).abs().mean(),
            "leg": (pred.lower_positions - lower).abs().mean(),
            "pos": (self._fk(pred) - positions).abs().mean(),
            "bone": bone_loss(pred, pred.hip_rotation, sk),
            "foot": (skating / counts.clamp_min(1.0)).mean(),
        }

    WEIGHTS = {"manifold": {"rec": 1.0, "kl": 1.0, "foot": 1.0, "bone": 1.0},
               "sampler": {"rot": 1.0, "leg": 1.0, "pos": 0.5, "bone": 0.5, "foot": 0.5}}

    def effective_weights(self) -> dict:
        """What each raw term is multiplied by in the total: its weight over its scale."""
        weights = dict(self.WEIGHTS[self.config.kind])
        scales = dict(self.loss_scales)
        if self.config.kind == "manifold":
            weights["kl"] = self.config.kl_weight
            if self.config.kl_normalisation == "per_dimension":
                scales["kl"] = 1.0  # nats per dimension: not divided by its near-zero untrained value
        elif self.config.loss_units == "si":
            scales = {k: (1.0 if k == "rot" else CENTIMETRES_PER_METRE) for k in weights}
        elif self.config.loss_units != "untrained":
            raise TrainingError(f"loss_units must be 'si' or 'untrained', not {self.config.loss_units!r}")
        return {k: weights[k] / scales[k] for k in weights if k in scales}

    def total_loss(self, terms: dict):
        weights = self.effective_weights()
        return sum(weights[k] * v for k, v in terms.items())

    def measure_loss_scales(self):
        """Each term's value for the untrained network on a fixed batch (stage 2 terms included)."""
        g = torch.Generator().manual_seed(self.config.seed + 12345)
        batch, n = self.sample_batch(g)
        with torch.no_grad(), self.autocast():
            terms = self.raw_losses(batch, n, stage=2, sampling_probability=0.0, generator=g)
        if self.world > 1:  # the scales of the whole batch, the same on every rank
            values = torch.stack([torch.as_tensor(v, dtype=torch.float32, device=self.device) for v in terms.values()])
            dist.all_reduce(values)
            terms = dict(zip(terms, (values / self.world).tolist()))
        self.loss_scales = {k: max(float(v), 1e-8) for k, v in terms.items()}

    # --- checkpoints ---

    def state_dict(self, inference_only: bool = False) -> dict:
        model_state = {k: v for k, v in self.model.state_dict().items()
                       if not (self.config.kind == "sampler" and k.startswith("manifold."))}
        ckpt = {
            "kind": self.config.kind,
            "precision": self.precision,
            "train_config": dataclasses.asdict(self.config),
            "model_config": dataclasses.asdict(self.model.cfg),
            "skeleton": self.skeleton.to_dict(),
            "dataset": self.data.name,
            "step": self.step,
            "stage": self.stage,
            "elapsed_seconds": self.elapsed,
            "loss_scales": self.loss_scales,
            "model": model_state,
            "torch_version": torch.__version__,
        }
        if self.config.kind == "sampler":
            ckpt["manifold"] = self.model.manifold.state_dict()
            ckpt["manifold_config"] = dataclasses.asdict(self.model.manifold.cfg)
        if not inference_only:
            ckpt["optimizer"] = self.optimizer.state_dict()
            ckpt["rng"] = {"torch": torch.get_rng_state(), "generator": self.generator.get_state(),
                           "numpy": np.random.get_state(), "python": random.getstate()}
        return ckpt

    def save_checkpoint(self):
        if self.is_main:
            atomic.torch_save(self.state_dict(), self.checkpoint_path)
        self._barrier()

    # Fields that may change between a run and its resumption without changing what is trained.
    # A run may move between machines (device, threads), but not between precisions: that
    # changes what is computed.
    BOOKKEEPING = {"run_dir", "data_path", "max_minutes", "stop_at_step", "checkpoint_every", "log_every", "threads",
                   "progress", "iterations", "manifold_checkpoint", "device"}

    def load_checkpoint(self):
        ckpt = torch.load(self.checkpoint_path, weights_only=False, map_location=self.device)
        if ckpt["kind"] != self.config.kind:
            raise TrainingError(f"{self.checkpoint_path}: a {ckpt['kind']} checkpoint, not a {self.config.kind} one")
        current = json.loads(json.dumps(dataclasses.asdict(self.config)))
        stored = json.loads(json.dumps(ckpt["train_config"]))
        # Model settings compare with their defaults filled in: {} and the defaults are the same run.
        current["model"] = json.loads(json.dumps(dataclasses.asdict(self.config.model_config())))
        stored["model"] = json.loads(json.dumps(ckpt["model_config"]))
        # A model setting since removed (read by nothing) is not a difference either.
        stored["model"] = {k: v for k, v in stored["model"].items() if k in current["model"]}
        # A field the checkpoint does not know was added later, at its default: not a difference.
        differ = sorted(k for k in current if k not in self.BOOKKEEPING and k in stored and current[k] != stored[k])
        if differ:
            raise TrainingError(f"{self.checkpoint_path} was trained with other settings ({', '.join(differ)}); "
                                f"use another run_dir or the same settings")
        self.model.load_state_dict(ckpt["model"], strict=False)
        if "manifold" in ckpt:
            self.model.manifold.load_state_dict(ckpt["manifold"])
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.step, self.stage, self.elapsed = ckpt["step"], ckpt["stage"], ckpt["elapsed_seconds"]
        self.loss_scales = ckpt["loss_scales"]
        torch.set_rng_state(ckpt["rng"]["torch"].cpu())
        self.generator.set_state(ckpt["rng"]["generator"].cpu())
        np.random.set_state(ckpt["rng"]["numpy"])
        random.setstate(ckpt["rng"]["python"])
        if self.is_main:
            self._truncate_log(self.step)

    def export(self, path, inference_only: bool = True) -> str:
        """Write a release checkpoint (weights, configs, statistics; no optimiser), enter it in
        the ``SHA256SUMS`` beside it, and return its SHA-256."""
        state = self.state_dict(inference_only=inference_only)
        if self.device.type != "cpu":
            state = _to_cpu(state)
        atomic.torch_save(state, Path(path))
        return record_release(path)

    # --- logging ---

    LOG_FIELDS_BASE = ["step", "stage", "lr", "sampling_probability", "loss", "seconds"]

    def _log_fields(self):
        terms = list(self.WEIGHTS[self.config.kind])
        return self.LOG_FIELDS_BASE + terms

    def _truncate_log(self, step: int):
        if not self.log_path.exists():
            return
        with open(self.log_path, newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if int(r["step"]) <= step]
        self._write_log(rows)

    def _write_log(self, rows):
        tmp = self.log_path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=self._log_fields())
            writer.writeheader()
            writer.writerows(rows)
        os.replace(tmp, self.log_path)

    def _append_log(self, row: dict):
        new = not self.log_path.exists()
        with open(self.log_path, "a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=self._log_fields())
            if new:
                writer.writeheader()
            writer.writerow(row)

    # --- the loop ---

    def train_step(self) -> tuple[float, dict]:
        """One optimiser step: (loss averaged over ranks, this rank's raw loss terms).

        Stops with :class:`TrainingError` before the weights change when the loss or any
        gradient is not finite, so the last checkpoint stays the last good one.
        """
        self.stage = self.stage_of(self.step)
        lr = self.learning_rate(self.step)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        p = self.sampling_probability(self.step)
        with record_function("train.data"):
            batch, n = self.sample_batch(self.generator)
        with self.autocast(), record_function("train.forward"):
            terms = self.objective(batch, n, self.stage, p, self.generator)
            loss = self.total_loss(terms)
        values = {k: float(v.detach()) if torch.is_tensor(v) else float(v) for k, v in terms.items()}
        loss_value = self._mean_over_ranks(loss.detach().float())
        if not math.isfinite(loss_value):
            self._stop(f"non-finite loss at step {self.step}", values)
        self.optimizer.zero_grad(set_to_none=True)
        with record_function("train.backward"):
            loss.backward()
        with record_function("train.optimizer"):
            grads = [q.grad for q in self.model.parameters() if q.grad is not None]
            if grads and not bool(torch.isfinite(torch.stack([g.abs().max() for g in grads]).max())):
                self._stop(f"non-finite gradient at step {self.step}", values)
            self.optimizer.step()
        self.step += 1
        self.last_terms = values
        self._last = {"lr": lr, "sampling_probability": p}
        return loss_value, values

    def _mean_over_ranks(self, value: torch.Tensor) -> float:
        if self.world > 1:
            dist.all_reduce(value)
            value = value / self.world
        return float(value)

    def _stop(self, what: str, values: dict):
        last = " (none written yet)"
        if self.checkpoint_path.exists():
            last = f" (step {torch.load(self.checkpoint_path, weights_only=False, map_location='cpu')['step']})"
        raise TrainingError(f"{what} of {self.config.run_dir} (terms: {values}); training stopped. "
                            f"The last good checkpoint is {self.checkpoint_path}{last}")

    def run(self) -> dict:
        cfg = self.config
        if self.is_main:
            self.run_dir.mkdir(parents=True, exist_ok=True)
        self._barrier()
        if self.checkpoint_path.exists():
            self.load_checkpoint()
        else:
            if self.is_main and self.log_path.exists():
                self.log_path.unlink()
            self.measure_loss_scales()
        if self.is_main:
            atomic.write_text(self.run_dir / "config.json", json.dumps(dataclasses.asdict(cfg), indent=1))
        self.model.train()
        start = time.perf_counter()
        elapsed0 = self.elapsed
        bar = None
        if cfg.progress and self.is_main:
            from tqdm.auto import tqdm

            bar = tqdm(total=self.total_iterations, initial=self.step, desc=f"{cfg.kind}", mininterval=5.0)
        stopped_by_budget = False
        while self.step < self.total_iterations and not (cfg.stop_at_step and self.step >= cfg.stop_at_step):
            if cfg.max_minutes and self._budget_spent(start):
                stopped_by_budget = True
                break
            loss_value, values = self.train_step()
            self.elapsed = elapsed0 + time.perf_counter() - start
            if self.is_main and (self.step % cfg.log_every == 0 or self.step == self.total_iterations):
                row = {"step": self.step, "stage": self.stage, "lr": self._last["lr"],
                       "sampling_probability": self._last["sampling_probability"],
                       "loss": loss_value, "seconds": round(self.elapsed, 2)}
                row.update({k: values.get(k, "") for k in self.WEIGHTS[cfg.kind]})
                self._append_log(row)
            if bar is not None:
                bar.update(1)
                if self.step % cfg.log_every == 0:
                    bar.set_postfix({k: f"{v:.3g}" for k, v in values.items()})
            if cfg.kind == "manifold" and self.step == cfg.stage1_iterations and self.is_main:
                # Kept so that stage 2's effect (foot and bone losses) can be measured against it;
                # written before any checkpoint of stage 2, so a kill cannot leave a run without it.
                atomic.torch_save(self.state_dict(inference_only=True), self.run_dir / "stage1.pt")
            if self.step % cfg.checkpoint_every == 0:
                self.save_checkpoint()
            if cfg.stop_at_step and self.step >= cfg.stop_at_step:
                break
        if bar is not None:
            bar.close()
        self.save_checkpoint()
        return {"step": self.step, "total": self.total_iterations, "finished": self.step >= self.total_iterations,
                "stopped_by_budget": stopped_by_budget, "elapsed_seconds": self.elapsed}

    def _budget_spent(self, start: float) -> bool:
        """The wall-clock budget, decided by rank 0 so that every rank stops at the same step."""
        spent = torch.tensor(float((time.perf_counter() - start) / 60.0 >= self.config.max_minutes))
        if self.world > 1:
            dist.broadcast(spent, 0)
        return bool(spent)

    def _barrier(self):
        if self.world > 1:
            dist.barrier()


# --- loading trained models ------------------------------------------------------------------


def _to_cpu(obj):
    if torch.is_tensor(obj):
        return obj.cpu()
    if isinstance(obj, dict):
        return {k: _to_cpu(v) for k, v in obj.items()}
    return obj


def train(config: TrainConfig, data: MotionData | None = None) -> dict:
    return Trainer(config, data).run()


# --- command line ----------------------------------------------------------------------------


def main(argv=None) -> int:
    """``python -m motion_transition.train --config RUN.json [--set key=value ...]``; under
    ``torchrun --nproc_per_node N`` the same command trains data-parallel on N ranks."""
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="python -m motion_transition.train", description=main.__doc__.split(";")[0])
    parser.add_argument("--config", type=Path, help="a JSON file of TrainConfig fields (a run's config.json will do)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override one field; VALUE is JSON (a bare word is a string)")
    args = parser.parse_args(argv)
    fields = json.loads(args.config.read_text()) if args.config else {}
    for item in args.set:
        key, _, value = item.partition("=")
        try:
            fields[key] = json.loads(value)
        except json.JSONDecodeError:
            fields[key] = value
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(fields) - known)
    if unknown:
        print(f"train: unknown TrainConfig fields: {', '.join(unknown)}", file=sys.stderr)
        return 2
    config = TrainConfig(**{k: tuple(v) if k == "betas" else v for k, v in fields.items()})
    try:
        outcome = train(config)
    except TrainingError as error:
        print(f"train: {error}", file=sys.stderr)
        return 1
    finally:
        if dist.is_available() and dist.is_initialized():
            dist.destroy_process_group()
    if int(os.environ.get("RANK", "0")) == 0:
        print(json.dumps(outcome))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
