"""A training run's configuration (:class:`TrainConfig`, one dataclass for both networks; a
run's ``config.json`` and every checkpoint carry it) and the paper's schedule lengths.

Speed (the paper trains on a GPU at batch 32; this study mostly has two CPU cores):

* ``threads``: torch intra-op threads of the run (both cores for one run);
* ``precision``: ``"auto"`` autocasts the matrix products to bfloat16 where the hardware
  multiplies it natively (CUDA; CPUs with AMX or AVX512-BF16), float32 elsewhere; weights
  and optimiser state stay float32 (:mod:`motion_transition.util.hardware`);
* ``lr_batch_rule``: how the learning rate follows a batch larger than the paper's, by
  ``(batch_size / lr_reference_batch) ** power`` with power 1/2 for ``"sqrt"`` (the square-root
  rule for Adam-type optimisers, Malladi et al. 2022) and 1 for ``"linear"``;
* ``fused_step``: the sampler skips its parse decoder on the teacher-forced context frames
  (their outputs are discarded) and computes its five loss terms once over all generated
  frames instead of frame by frame; ``False`` is the original loop, kept as the benchmark's
  reference;
* ``compile_step``: the sampler's per-frame step goes through ``torch.compile`` (TorchInductor's
  C++ kernels fuse its many small element-wise operations; the matrix products stay MKL's).
  The first iterations pay the compilation (about a minute and a half on two cores), so the
  tiny profile leaves it off;
* ``device``: ``"auto"`` is CUDA when present. Under ``torchrun`` (``WORLD_SIZE`` > 1) the run
  is data-parallel (DDP; NCCL on GPUs, gloo on CPUs): every rank draws the same global batch
  and trains on its share of the rows, so N ranks compute what one process computes on the
  whole batch; rank 0 writes the checkpoints and the log.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from motion_transition.models.model import ManifoldConfig, SamplerConfig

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
    # The other guard against collapse (Bowman et al. 2016): the KL weight rises linearly from 0
    # to kl_weight over this many epochs of stage 1; 0 = constant from the start.
    kl_warmup_epochs: float = 0.0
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
    # weight. "cm" keeps positions in centimetres, the unit of Bandai-Namco-2 and LaFAN1 (the
    # paper does not say which it used): each position term then weighs 100x what it does in SI
    # units, so the foot and FK terms outweigh the rotation term. "untrained" divides each term
    # by its untrained value instead (the first recipe: there the rotation term effectively
    # weighed ~190x the FK position term).
    loss_units: str = "si"            # "si" | "cm" | "untrained"
    # optimiser
    lr: float = 1e-4                  # [paper] 1e-4 for the manifold, 1e-3 for the sampler
    lr_final: float = 1e-5            # [paper] manifold; the sampler keeps lr constant when equal
    # Manifold stage 2 warms up to this rate; 0 = back to ``lr`` (the paper's schedule). The
    # committed full run's stage 2 at 1e-3 raised the decoded foot skate 0.18 -> 0.34 cm/frame.
    stage2_lr: float = 0.0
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
    compile_step: bool = False
    model: dict = field(default_factory=dict)  # ManifoldConfig / SamplerConfig fields

    def model_config(self):
        cls = ManifoldConfig if self.kind == "manifold" else SamplerConfig
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(self.model) - known
        if unknown:
            raise TrainingError(f"unknown {cls.__name__} fields: {', '.join(sorted(unknown))}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in self.model.items()})


