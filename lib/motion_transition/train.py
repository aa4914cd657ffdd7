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
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import os
import random
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from . import atomic
from . import rotations as rot
from .datasets import MotionData, load_motion_data
from .features import MotionFrames, heading, motion_frames, rotation_to_character, to_character
from .model import (CharacterState, ManifoldConfig, MotionManifold, SamplerConfig, TransitionSampler, blend_states,
                    condition_inputs, state_positions)
from .skeleton import Skeleton

PAPER_MANIFOLD_ITERATIONS = 50_000   # the stage-1 learning-rate decay horizon of the paper
PAPER_SAMPLER_ITERATIONS = 300_000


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
    # the committed run collapsed (all 32 dimensions). kl_weight < 1 (a beta-VAE weight) is
    # the knob against it; 1.0 is the paper's setting.
    kl_weight: float = 1.0
    # sampler
    iterations: int = 2000
    manifold_checkpoint: str = ""
    min_transition: int = 5           # [paper]
    max_transition: int = 30          # [paper]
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
    model: dict = field(default_factory=dict)  # ManifoldConfig / SamplerConfig fields

    def model_config(self):
        cls = ManifoldConfig if self.kind == "manifold" else SamplerConfig
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(self.model) - known
        if unknown:
            raise TrainingError(f"unknown {cls.__name__} fields: {', '.join(sorted(unknown))}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in self.model.items()})


# --- data ------------------------------------------------------------------------------------


def training_frames(data: MotionData, window: int, offset: int) -> MotionFrames:
    q, p, _ = data.windows("train", window, offset)
    if len(q) == 0:
        raise TrainingError(f"{data.name}: no training windows of {window} frames")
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


def next_hip_in_current_axes(current: CharacterState, nxt: CharacterState, skeleton: Skeleton):
    """The next hip displacement and 6-D rotation in the current frame's character axes."""
    psi = heading(current.hip_rotation, skeleton)
    v = to_character((nxt.hip_position - current.hip_position)[:, None], psi)[:, 0]
    r6 = rot.matrix_to_sixd(rotation_to_character(nxt.hip_rotation, psi))
    return v, r6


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
    offsets = torch.as_tensor(skeleton.offsets, dtype=pred.lower_positions.dtype)
    up_legs = (true_hip_rotation[:, None] @ offsets[[lower[0], lower[4]], :, None])[..., 0]    # (B, 2, 3)
    p = pred.lower_positions
    chains = [(up_legs[:, 0], p[:, 0]), (p[:, 0], p[:, 1]), (p[:, 1], p[:, 2]),
              (up_legs[:, 1], p[:, 3]), (p[:, 3], p[:, 4]), (p[:, 4], p[:, 5])]
    lengths = torch.linalg.norm(offsets[[lower[1], lower[2], lower[3], lower[5], lower[6], lower[7]]], dim=-1)
    err = [torch.abs(torch.linalg.norm(a - b, dim=-1) - lengths[k]) for k, (a, b) in enumerate(chains)]
    return torch.stack(err, -1).mean()


FEET_IN_LOWER_POSITIONS = [1, 2, 4, 5]  # foot, toe of each side inside lower_positional


def foot_loss(pred: CharacterState, contacts):
    """Mean ground speed ``|v_L + v_h|`` of the feet that the ground truth has in contact."""
    v = pred.lower_velocity[:, FEET_IN_LOWER_POSITIONS] + pred.hip_velocity[:, None]
    speed = torch.linalg.norm(v, dim=-1)
    return (speed * contacts).sum() / contacts.sum().clamp_min(1.0)


def kl_loss(mu, logvar):
    return (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).sum(-1).mean()


# --- the trainer -----------------------------------------------------------------------------


def file_sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class Trainer:
    """Trains one run; :meth:`run` resumes from ``run_dir/checkpoint.pt`` when it exists."""

    def __init__(self, config: TrainConfig, data: MotionData | None = None):
        self.config = config
        if config.threads:
            torch.set_num_threads(config.threads)
        self.run_dir = Path(config.run_dir)
        self.checkpoint_path = self.run_dir / "checkpoint.pt"
        self.log_path = self.run_dir / "log.csv"
        self.data = data or load_motion_data(config.dataset, config.data_path)
        self.skeleton = self.data.skeleton
        self.frames = training_frames(self.data, config.window, config.window_offset)
        self._seed_everything(config.seed)
        self.generator = torch.Generator().manual_seed(config.seed)
        self.model = self._build_model()
        self.optimizer = torch.optim.Adam([p for p in self.model.parameters() if p.requires_grad], lr=config.lr,
                                          betas=tuple(config.betas), amsgrad=True)
        self.step, self.stage, self.elapsed = 0, 1, 0.0
        self.loss_scales: dict[str, float] = {}
        self.fixed_batch = None
        self.last_terms: dict[str, float] = {}

    # --- construction ---

    @staticmethod
    def _seed_everything(seed: int):
        random.seed(seed)
        np.random.seed(seed)
        torch.manual_seed(seed)

    def _build_model(self):
        cfg = self.config
        if cfg.kind == "manifold":
            model = MotionManifold(self.skeleton, cfg.model_config())
            manifold_statistics(model, self.frames)
            return model
        if not cfg.manifold_checkpoint:
            raise TrainingError("a sampler run needs manifold_checkpoint (a trained manifold)")
        manifold = load_manifold(cfg.manifold_checkpoint)
        if not manifold.skeleton.same_hierarchy(self.skeleton):
            raise TrainingError(f"{cfg.manifold_checkpoint}: trained on another skeleton than {cfg.dataset}'s")
        model = TransitionSampler(self.skeleton, manifold, cfg.model_config())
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
        cfg = self.config
        W, T = self.frames.hip_position.shape[:2]
        w = torch.randint(0, W, (cfg.batch_size,), generator=generator)
        if cfg.kind == "manifold":
            half = torch.randint(0, 2, (cfg.batch_size,), generator=generator)
            start = half * cfg.sequence_length
            t = start[:, None] + torch.arange(cfg.sequence_length)
            return self.frames_at(w, t), None
        n = int(torch.randint(cfg.min_transition, cfg.max_transition + 1, (1,), generator=generator))
        length = self.model.cfg.context_frames + n + 1
        start = torch.randint(0, T - length + 1, (cfg.batch_size,), generator=generator)
        t = start[:, None] + torch.arange(length)
        return self.frames_at(w, t), n

    def frames_at(self, w, t) -> MotionFrames:
        f = self.frames
        return MotionFrames(*(getattr(f, name)[w[:, None], t] for name in MotionFrames.__dataclass_fields__))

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
        for i in range(1, T - 1):
            true = CharacterState.from_frames(frames, i)
            true_next = CharacterState.from_frames(frames, i + 1)
            cond_true, _ = condition_inputs(true, sk)
            cond_next, _ = condition_inputs(true_next, sk)
            mu, logvar = model.encode(cond_true, cond_next)
            z = mu + torch.randn(mu.shape, generator=generator) * torch.exp(0.5 * logvar)
            v_h, r6_h = next_hip_in_current_axes(state, true_next, sk)
            pred = model.decode_next(state, v_h, r6_h, z)
            rec = (pred.lower_positions - true_next.lower_positions).pow(2).mean() + \
                  (pred.rot6[:, sk.lower] - true_next.rot6[:, sk.lower]).pow(2).mean()
            terms["rec"] = terms["rec"] + rec / steps
            terms["kl"] = terms["kl"] + kl_loss(mu, logvar) / steps
            if stage >= 2 or not self.loss_scales:
                terms["foot"] = terms["foot"] + foot_loss(pred, frames.contacts[:, i + 1]) / steps
                terms["bone"] = terms["bone"] + bone_loss(pred, true_next.hip_rotation, sk) / steps
            use_pred = torch.rand(pred.hip_position.shape[0], generator=generator) < p
            state = blend_states(pred, true_next, use_pred)
        if stage < 2 and self.loss_scales:
            terms.pop("foot"), terms.pop("bone")
        return terms

    def _sampler_losses(self, frames: MotionFrames, n: int, generator):
        model, sk = self.model, self.skeleton
        C = model.cfg.context_frames
        target_index = C + n
        noise = model.draw_noise(frames.hip_position.shape[0], generator) if model.cfg.target_noise else None
        states = model.rollout(frames, n, target_index, noise=noise, include_target=True)
        terms = {"rot": 0.0, "leg": 0.0, "pos": 0.0, "bone": 0.0, "foot": 0.0}
        for k, pred in enumerate(states):
            i = C + k
            true = CharacterState.from_frames(frames, i)
            terms["rot"] = terms["rot"] + ((pred.rot6[:, sk.lower] - true.rot6[:, sk.lower]).abs().mean()
                                           + (pred.rot6[:, sk.upper] - true.rot6[:, sk.upper]).abs().mean())
            terms["leg"] = terms["leg"] + (pred.lower_positions - true.lower_positions).abs().mean()
            terms["pos"] = terms["pos"] + (state_positions(pred, sk) - frames.positions[:, i]).abs().mean()
            terms["bone"] = terms["bone"] + bone_loss(pred, pred.hip_rotation, sk)
            terms["foot"] = terms["foot"] + foot_loss(pred, frames.contacts[:, i])
        return {k: v / len(states) for k, v in terms.items()}

    WEIGHTS = {"manifold": {"rec": 1.0, "kl": 1.0, "foot": 1.0, "bone": 1.0},
               "sampler": {"rot": 1.0, "leg": 1.0, "pos": 0.5, "bone": 0.5, "foot": 0.5}}

    def total_loss(self, terms: dict):
        weights = dict(self.WEIGHTS[self.config.kind])
        if self.config.kind == "manifold":
            weights["kl"] = self.config.kl_weight
        return sum(weights[k] * v / self.loss_scales[k] for k, v in terms.items())

    def measure_loss_scales(self):
        """Each term's value for the untrained network on a fixed batch (stage 2 terms included)."""
        g = torch.Generator().manual_seed(self.config.seed + 12345)
        batch, n = self.sample_batch(g)
        with torch.no_grad():
            terms = self.raw_losses(batch, n, stage=2, sampling_probability=0.0, generator=g)
        self.loss_scales = {k: max(float(v), 1e-8) for k, v in terms.items()}

    # --- checkpoints ---

    def state_dict(self, inference_only: bool = False) -> dict:
        model_state = {k: v for k, v in self.model.state_dict().items()
                       if not (self.config.kind == "sampler" and k.startswith("manifold."))}
        ckpt = {
            "kind": self.config.kind,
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
        atomic.torch_save(self.state_dict(), self.checkpoint_path)

    # Fields that may change between a run and its resumption without changing what is trained.
    BOOKKEEPING = {"run_dir", "data_path", "max_minutes", "stop_at_step", "checkpoint_every", "log_every", "threads",
                   "progress", "iterations", "manifold_checkpoint"}

    def load_checkpoint(self):
        ckpt = torch.load(self.checkpoint_path, weights_only=False)
        if ckpt["kind"] != self.config.kind:
            raise TrainingError(f"{self.checkpoint_path}: a {ckpt['kind']} checkpoint, not a {self.config.kind} one")
        current = json.loads(json.dumps(dataclasses.asdict(self.config)))
        stored = json.loads(json.dumps(ckpt["train_config"]))
        # Model settings compare with their defaults filled in: {} and the defaults are the same run.
        current["model"] = json.loads(json.dumps(dataclasses.asdict(self.config.model_config())))
        stored["model"] = json.loads(json.dumps(ckpt["model_config"]))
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
        torch.set_rng_state(ckpt["rng"]["torch"])
        self.generator.set_state(ckpt["rng"]["generator"])
        np.random.set_state(ckpt["rng"]["numpy"])
        random.setstate(ckpt["rng"]["python"])
        self._truncate_log(self.step)

    def export(self, path, inference_only: bool = True) -> str:
        """Write a release checkpoint (weights, configs, statistics; no optimiser) and return its SHA-256."""
        atomic.torch_save(self.state_dict(inference_only=inference_only), Path(path))
        return file_sha256(path)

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

    def run(self) -> dict:
        cfg = self.config
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if self.checkpoint_path.exists():
            self.load_checkpoint()
        else:
            if self.log_path.exists():
                self.log_path.unlink()
            self.measure_loss_scales()
        (self.run_dir / "config.json").write_text(json.dumps(dataclasses.asdict(cfg), indent=1))
        self.model.train()
        start = time.perf_counter()
        elapsed0 = self.elapsed
        bar = None
        if cfg.progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=self.total_iterations, initial=self.step, desc=f"{cfg.kind}", mininterval=5.0)
        stopped_by_budget = False
        while self.step < self.total_iterations and not (cfg.stop_at_step and self.step >= cfg.stop_at_step):
            if cfg.max_minutes and (time.perf_counter() - start) / 60.0 >= cfg.max_minutes:
                stopped_by_budget = True
                break
            self.stage = self.stage_of(self.step)
            lr = self.learning_rate(self.step)
            for group in self.optimizer.param_groups:
                group["lr"] = lr
            p = self.sampling_probability(self.step)
            batch, n = self.sample_batch(self.generator)
            terms = self.raw_losses(batch, n, self.stage, p, self.generator)
            loss = self.total_loss(terms)
            loss_value = float(loss.detach())
            values = {k: float(v.detach()) if torch.is_tensor(v) else float(v) for k, v in terms.items()}
            if not math.isfinite(loss_value):
                raise TrainingError(
                    f"non-finite loss at step {self.step} of {cfg.run_dir} (terms: {values}); training stopped. "
                    f"The last good checkpoint is {self.checkpoint_path}"
                    + (f" (step {torch.load(self.checkpoint_path, weights_only=False)['step']})" if self.checkpoint_path.exists() else " (none written yet)")
                )
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            self.step += 1
            self.elapsed = elapsed0 + time.perf_counter() - start
            self.last_terms = values
            if self.step % cfg.log_every == 0 or self.step == self.total_iterations:
                row = {"step": self.step, "stage": self.stage, "lr": lr, "sampling_probability": p,
                       "loss": loss_value, "seconds": round(self.elapsed, 2)}
                row.update({k: values.get(k, "") for k in self.WEIGHTS[cfg.kind]})
                self._append_log(row)
            if bar is not None:
                bar.update(1)
                if self.step % cfg.log_every == 0:
                    bar.set_postfix({k: f"{v:.3g}" for k, v in values.items()})
            if self.step % cfg.checkpoint_every == 0:
                self.save_checkpoint()
            if cfg.kind == "manifold" and self.step == cfg.stage1_iterations:
                # Kept so that stage 2's effect (foot and bone losses) can be measured against it.
                atomic.torch_save(self.state_dict(inference_only=True), self.run_dir / "stage1.pt")
            if cfg.stop_at_step and self.step >= cfg.stop_at_step:
                break
        if bar is not None:
            bar.close()
        self.save_checkpoint()
        return {"step": self.step, "total": self.total_iterations, "finished": self.step >= self.total_iterations,
                "stopped_by_budget": stopped_by_budget, "elapsed_seconds": self.elapsed}


# --- loading trained models ------------------------------------------------------------------


def _config_from(cls, d: dict):
    known = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in known})


def load_manifold(path) -> MotionManifold:
    ckpt = torch.load(path, weights_only=False)
    if ckpt.get("kind") != "manifold":
        raise TrainingError(f"{path}: not a manifold checkpoint")
    model = MotionManifold(Skeleton.from_dict(ckpt["skeleton"]), _config_from(ManifoldConfig, ckpt["model_config"]))
    model.load_state_dict(ckpt["model"])
    model.eval()
    return model


def load_sampler(path) -> TransitionSampler:
    ckpt = torch.load(path, weights_only=False)
    if ckpt.get("kind") != "sampler":
        raise TrainingError(f"{path}: not a sampler checkpoint")
    skeleton = Skeleton.from_dict(ckpt["skeleton"])
    manifold = MotionManifold(skeleton, _config_from(ManifoldConfig, ckpt["manifold_config"]))
    manifold.load_state_dict(ckpt["manifold"])
    model = TransitionSampler(skeleton, manifold, _config_from(SamplerConfig, ckpt["model_config"]))
    model.load_state_dict(ckpt["model"], strict=False)
    model.eval()
    return model


def train(config: TrainConfig, data: MotionData | None = None) -> dict:
    return Trainer(config, data).run()
