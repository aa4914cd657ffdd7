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
  ``warmup_epochs`` to ``lr`` (or to ``stage2_lr`` when set) then falls at the stage-1 rate.
* sampler: ``L_rot + L_leg + 0.5 L_pos,rot + 0.5 L_bone + 0.5 L_foot``; AMSGrad, ``lr`` 1e-3;
  a transition length drawn from ``[min_transition, max_transition]`` every step.

The manifold's terms are divided by their values for the untrained network (the paper's rule;
the KL per latent dimension, ``kl_normalisation``); the sampler's are in ``loss_units`` (SI).

A run with ``init_checkpoint`` is a fine-tune: it starts from that checkpoint's weights (and, by
default, its statistics and loss scales) instead of a random initialisation, its step counter
at 0, after the data set's skeleton was found to be the checkpoint's
(:mod:`motion_transition.training.finetune`).

The configuration and its speed settings: :mod:`motion_transition.training.config`; the
loss terms: :mod:`motion_transition.training.losses`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import random
import time
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.profiler import record_function

from motion_transition.data.datasets import SPLITS, MotionData, load_motion_data, select_split
from motion_transition.data.features import MotionFrames, next_hip_in_current_axes
from motion_transition.models import checkpoints
from motion_transition.models.checkpoints import load_manifold
from motion_transition.models.model import CharacterState, MotionManifold, TransitionSampler, blend_states, state_positions
from motion_transition.training import finetune
from motion_transition.training.checkpointing import CheckpointMixin
from motion_transition.training.compiled import compiled_step
from motion_transition.training.config import CENTIMETRES_PER_METRE, LR_BATCH_POWER, TrainConfig, TrainingError
from motion_transition.training.log import RESUMES, append_log, log_fields, record_resume, truncate_log
from motion_transition.training.losses import bone_loss, foot_ground_speed, foot_loss, kl_loss, stack_states
from motion_transition.training.windows import manifold_statistics, sampler_statistics, states_at, training_frames
from motion_transition.util import atomic, hardware


class _Objective(torch.nn.Module):
    """The loss terms of one batch as a module call, so that DDP can wrap it."""

    def __init__(self, trainer: "Trainer"):
        super().__init__()
        self.model = trainer.model
        self._trainer = [trainer]  # a list, so the trainer is not registered as a submodule

    def forward(self, batch, n, stage: int, sampling_probability: float, generator):
        return self._trainer[0].raw_losses(batch, n, stage, sampling_probability, generator)


class Trainer(CheckpointMixin):
    """Trains one run; :meth:`run` resumes from ``run_dir/checkpoint.pt`` when it exists."""

    def __init__(self, config: TrainConfig, data: MotionData | None = None):
        self.config = config
        if config.threads:
            torch.set_num_threads(config.threads)
        if config.lr_batch_rule not in LR_BATCH_POWER:
            raise TrainingError(f"lr_batch_rule must be one of {', '.join(LR_BATCH_POWER)}, not {config.lr_batch_rule!r}")
        self.rank, self.world = hardware.init_distributed(config.device)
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
        self.data = data or load_motion_data(config.dataset, config.data_path, options=config.data_options())
        if config.split not in SPLITS:
            raise TrainingError(f"split must be one of {', '.join(SPLITS)}, not {config.split!r}")
        self.data = select_split(self.data, config.split)
        self.skeleton = self.data.skeleton
        # A fine-tune (training/finetune.py) is checked here, before any window is cut: the init
        # checkpoint's kind and skeleton; its model fields become the run's.
        self.finetune = finetune.start(config, self.skeleton, self.checkpoint_path)
        if self.finetune:
            self.config = config = self.finetune.config
        self.frames = training_frames(self.data, config.window, config.window_offset, config.mirror).to(self.device)
        self._seed_everything(config.seed)
        self.generator = torch.Generator().manual_seed(config.seed)
        self.model = self._build_model().to(self.device)
        if config.compile_step and config.kind == "sampler":
            self.model.step = compiled_step(self.model)
        self.objective = _Objective(self)
        if self.world > 1:
            self.objective = torch.nn.parallel.DistributedDataParallel(self.objective, broadcast_buffers=False)
        self.optimizer = torch.optim.Adam([p for p in self.model.parameters() if p.requires_grad], lr=config.lr,
                                          betas=tuple(config.betas), amsgrad=True)
        self.lr_factor = (config.batch_size / config.lr_reference_batch) ** LR_BATCH_POWER[config.lr_batch_rule]
        self.step, self.stage, self.elapsed = 0, 1, 0.0
        self.loss_scales: dict[str, float] = {}
        if self.finetune and not self.finetune.resuming:   # the scales the init weights were trained under
            self.loss_scales = {k: float(v) for k, v in (self.finetune.init.get("loss_scales") or {}).items()}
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
        cfg, fine = self.config, self.finetune
        # On the run's device before the statistics, which run the model's own z-scorings.
        if cfg.kind == "manifold":
            return self._start_weights(MotionManifold(self.skeleton, cfg.model_config()).to(self.device))
        if cfg.manifold_checkpoint:
            manifold = load_manifold(cfg.manifold_checkpoint)
        elif fine:   # a sampler fine-tune without manifold_checkpoint runs on the init sampler's manifold
            manifold = finetune.own_manifold(fine)
        else:
            raise TrainingError("a sampler run needs manifold_checkpoint (a trained manifold)")
        if not manifold.skeleton.same_hierarchy(self.skeleton):
            raise TrainingError(f"{cfg.manifold_checkpoint}: trained on another skeleton than {cfg.dataset}'s")
        if fine and not fine.resuming:
            finetune.check_manifold(manifold, fine, cfg)
            fine.record["manifold"] = finetune.manifold_record(cfg, fine.record)
        return self._start_weights(TransitionSampler(self.skeleton, manifold, cfg.model_config()).to(self.device))

    def _start_weights(self, model):
        """``model`` with its statistics from the training windows or, in a fine-tune, the init
        checkpoint's weights and statistics (recomputed under ``finetune_statistics="recompute"``;
        a resumed fine-tune takes both from its own checkpoint)."""
        cfg, fine = self.config, self.finetune
        if fine and fine.resuming:
            return model
        if fine:
            finetune.load_init_weights(model, fine, cfg.kind)
            if cfg.finetune_statistics == "keep":
                return model
        if cfg.kind == "manifold":
            manifold_statistics(model, self.frames)
        else:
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
        peak = cfg.stage2_lr or cfg.lr
        warmup = cfg.warmup_epochs * self.iterations_per_epoch
        if k < warmup:
            return peak * min(1.0, (k + 1) / warmup)
        return max(cfg.lr_final, peak - decay_per_step * (k - warmup))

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
        variational = model.cfg.variational
        positional = model.cfg.lower_body == "positions"
        B = frames.hip_position.shape[0]
        # The ground truth's c^{i+1} of every step in one call (windows first, frames 1 .. T-1).
        truth_conditions = model.condition(states_at(frames, torch.arange(1, T)))[0].view(B, T - 1, -1)
        for i in range(1, T - 1):
            true_next = CharacterState.from_frames(frames, i + 1)
            # The encoder sees the c^i the decoder is given: under scheduled sampling, the fed-back frame.
            condition = model.condition(state)
            mu, logvar = model.encode(condition[0], truth_conditions[:, i])
            if variational:
                z = mu + self.randn(mu.shape[-1], generator=generator).to(mu.dtype) * torch.exp(0.5 * logvar)
            else:
                z = mu  # the auto-encoder of Table 1: a deterministic code
            v_h, r6_h = next_hip_in_current_axes(state, true_next, sk)
            pred = model.decode_next(state, v_h, r6_h, z, condition=condition)
            # L_rec over what the manifold represents: the positional legs (unless rotation-based)
            # and the rotations it changes (the upper body's too on a full-body manifold).
            rec = (pred.rot6[:, model.joints] - true_next.rot6[:, model.joints]).pow(2).mean()
            if positional:
                rec = rec + (pred.lower_positions - true_next.lower_positions).pow(2).mean()
            terms["rec"] = terms["rec"] + rec / steps
            if variational:
                terms["kl"] = terms["kl"] + kl_loss(mu, logvar, cfg.kl_normalisation, cfg.kl_free_bits) / steps
            if stage >= 2 or not self.loss_scales:
                terms["foot"] = terms["foot"] + foot_loss(pred, frames.contacts[:, i + 1], self.contact_count(i + 1)) / steps
                if positional:  # forward kinematics keeps every bone its length: no term to learn
                    terms["bone"] = terms["bone"] + bone_loss(pred, true_next.hip_rotation, sk) / steps
            use_pred = self.rand(generator) < p
            state = blend_states(pred, true_next, use_pred)
        if stage < 2 and self.loss_scales:
            terms.pop("foot"), terms.pop("bone")
        if not positional:
            terms.pop("bone", None)
        if not variational:
            terms.pop("kl")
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
        drawn_feet = frames.positions[:, C - 1, sk.feet]   # for sampler_foot_term "rotations"
        for k, pred in enumerate(states):
            i = C + k
            true = CharacterState.from_frames(frames, i)
            terms["rot"] = terms["rot"] + ((pred.rot6[:, sk.lower] - true.rot6[:, sk.lower]).abs().mean()
                                           + (pred.rot6[:, sk.upper] - true.rot6[:, sk.upper]).abs().mean())
            terms["leg"] = terms["leg"] + (pred.lower_positions - true.lower_positions).abs().mean()
            fk = state_positions(pred, sk)
            terms["pos"] = terms["pos"] + (fk - frames.positions[:, i]).abs().mean()
            terms["bone"] = terms["bone"] + bone_loss(pred, pred.hip_rotation, sk)
            if self.config.sampler_foot_term == "rotations":
                speed = torch.linalg.norm(fk[:, sk.feet] - drawn_feet, dim=-1)
                drawn_feet = fk[:, sk.feet]
                count = frames.contacts[:, i].sum() if self.contact_count(i) is None else self.contact_count(i)
                terms["foot"] = terms["foot"] + (speed * frames.contacts[:, i]).sum() / count.clamp_min(1.0)
            else:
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
        fk = self._fk(pred)
        if self.config.sampler_foot_term == "rotations":
            # The drawn feet's speed: each frame's FK against the frame before (the last context
            # frame before the first generated one).
            feet = fk.view(S, B, -1, 3)[:, :, sk.feet]
            before = torch.cat((frames.positions[:, first - 1, sk.feet][None], feet[:-1]))
            speed = torch.linalg.norm(feet - before, dim=-1).flatten(0, 1)
        else:
            speed = foot_ground_speed(pred)
        skating = (speed * contacts).view(S, B, -1).sum(dim=(1, 2))
        counts = contacts.view(S, B, -1).sum(dim=(1, 2)) if self.contact_counts is None \
            else self.contact_counts[frame_range]
        return {
            "rot": (pred.rot6[:, sk.lower] - rot6[:, sk.lower]).abs().mean()
                   + (pred.rot6[:, sk.upper] - rot6[:, sk.upper]).abs().mean(),
            "leg": (pred.lower_positions - lower).abs().mean(),
            "pos": (fk - positions).abs().mean(),
            "bone": bone_loss(pred, pred.hip_rotation, sk),
            "foot": (skating / counts.clamp_min(1.0)).mean(),
        }

    WEIGHTS = {"manifold": {"rec": 1.0, "kl": 1.0, "foot": 1.0, "bone": 1.0},
               "sampler": {"rot": 1.0, "leg": 1.0, "pos": 0.5, "bone": 0.5, "foot": 0.5}}

    def effective_weights(self) -> dict:
        """What each raw term is multiplied by in the total: its weight over its scale."""
        weights = dict(self.WEIGHTS[self.config.kind])
        scales = dict(self.loss_scales)
        if self.config.kind == "sampler":
            # Off: still computed and logged, how much RTN skates as it trains.
            weights["foot"] = self.config.sampler_foot_weight if self.config.sampler_foot_loss else 0.0
        if self.config.kind == "manifold":
            weights["kl"] = self.config.kl_weight * self.kl_ramp(self.step)
            if self.config.kl_normalisation == "per_dimension":
                scales["kl"] = 1.0  # nats per dimension: not divided by its near-zero untrained value
        elif self.config.loss_units == "si":
            scales = {k: (1.0 if k == "rot" else CENTIMETRES_PER_METRE) for k in weights}
        elif self.config.loss_units == "cm":
            scales = {k: 1.0 for k in weights}  # the data's own unit: the terms are computed in cm
        elif self.config.loss_units != "untrained":
            raise TrainingError(f"loss_units must be 'si', 'cm' or 'untrained', not {self.config.loss_units!r}")
        return {k: weights[k] / scales[k] for k in weights if k in scales}

    def kl_ramp(self, step: int) -> float:
        """The KL weight's warm-up factor at ``step``: ``min(1, epoch / kl_warmup_epochs)``."""
        if self.config.kl_warmup_epochs <= 0:
            return 1.0
        return float(min(1.0, step / self.iterations_per_epoch / self.config.kl_warmup_epochs))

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

    # --- logging ---

    def _log_fields(self):
        # The sampler's loss depends on the step's random transition length: logged with it, so
        # curves can be binned by length (study.sweep_results.loss_curves).
        return log_fields(self.WEIGHTS[self.config.kind], with_transition=self.config.kind == "sampler")

    def _truncate_log(self, step: int):
        truncate_log(self.log_path, step, self._log_fields())

    def _append_log(self, row: dict):
        append_log(self.log_path, row, self._log_fields())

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
        self._transition = n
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
            last = f" (step {checkpoints.safe_load(self.checkpoint_path)['step']})"
        raise TrainingError(f"{what} of {self.config.run_dir} (terms: {values}); training stopped. "
                            f"The last good checkpoint is {self.checkpoint_path}{last}")

    def run(self) -> dict:
        """Trains to the budget, resuming ``run_dir``; refuses a run folder another process trains."""
        try:
            with atomic.exclusive(self.run_dir / ".lock", wait=False) if self.is_main else contextlib.nullcontext():
                return self._run()
        except atomic.LockHeld:
            raise TrainingError(f"{self.run_dir} is being trained by another process (its .lock is held)") from None

    def _run(self) -> dict:
        cfg = self.config
        self._barrier()
        if self.checkpoint_path.exists():
            self.load_checkpoint()
            if self.is_main and self.step < min(self.total_iterations, cfg.stop_at_step or self.total_iterations):
                record_resume(self.run_dir, self.step, self.elapsed)  # a finished run taken up is no resume
        else:
            if self.is_main:
                for stale in (self.log_path, self.run_dir / RESUMES):
                    stale.unlink(missing_ok=True)
            if not self.loss_scales:   # a fine-tune has its init checkpoint's
                self.measure_loss_scales()
        if self.is_main:
            atomic.write_text(self.run_dir / "config.json", json.dumps(dataclasses.asdict(cfg), indent=1))
            if self.finetune:
                finetune.write_record(self.run_dir, self.finetune.record)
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
                if cfg.kind == "sampler":
                    row["transition"] = self._transition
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
        outcome = {"step": self.step, "total": self.total_iterations, "finished": self.step >= self.total_iterations,
                   "stopped_by_budget": stopped_by_budget, "elapsed_seconds": self.elapsed}
        if self.finetune:
            outcome["init"] = self.finetune.record
        return outcome

    def _budget_spent(self, start: float) -> bool:
        """The wall-clock budget, decided by rank 0 so that every rank stops at the same step."""
        spent = torch.tensor(float((time.perf_counter() - start) / 60.0 >= self.config.max_minutes))
        if self.world > 1:
            dist.broadcast(spent, 0)
        return bool(spent)

    def _barrier(self):
        if self.world > 1:
            dist.barrier()


def train(config: TrainConfig, data: MotionData | None = None) -> dict:
    return Trainer(config, data).run()


