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
import json
import math
import typing
from dataclasses import dataclass, field

from motion_transition.data.errors import DataError
from motion_transition.data.generic_bvh import DEFAULT_SPLIT, SPLIT_RULE_FORMS, BVHOptions, parse_split_rule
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
    # dataset "bvh" only (any BVH files of one skeleton, data/generic_bvh.py): a JSON file naming
    # the hip and leg joints ("": found by name), and which files are test (every:N, regex:PATTERN
    # or none).
    skeleton_map: str = ""
    bvh_split: str = DEFAULT_SPLIT
    # Fine-tuning (training/finetune.py): a checkpoint of this run's kind (a release or another
    # run's checkpoint.pt) whose weights the run starts from instead of a random initialisation;
    # "" = from scratch. The data set's skeleton must be the checkpoint's (refused otherwise), the
    # architecture (``model``) is the checkpoint's, the optimiser is new and the step counter
    # starts at 0; the run has its own folder, log and checkpoints and resumes from its own.
    init_checkpoint: str = ""
    # The z-scoring statistics of a fine-tune: "keep" (default) the mean/std the init checkpoint
    # carries (the released normalisation, so its weights see the inputs they were trained on),
    # or "recompute" them from this run's training windows, as a run from scratch does.
    finetune_statistics: str = "keep"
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
    # The sampler's L_foot (weight 0.5). Off for RTN as the paper's Table 1 retrains it; on for
    # "RTN + skating loss" and for the method.
    sampler_foot_loss: bool = True
    # [open] What the sampler's L_foot measures. "positions": the paper's |v_L + v_h|, the
    # predicted hip-relative foot positions at the hip; "rotations": the feet that forward
    # kinematics of the predicted rotations puts in the world, the pose the character is drawn
    # in. On the released pair's standing windows the two disagree by 1.9 cm on average and the
    # drawn toes travel 4.75 cm in 30 frames where the positions travel 1.81 and the truth 0.28
    # (benchmarks/bench_foot_lock.py): the paper's term holds still what is not drawn.
    sampler_foot_term: str = "positions"
    # The sampler's L_foot weight: 0.5 [paper] (its Eq. for the sampler's loss). Issue 35's second
    # fix raises it, with the drawn-feet term: an [open] choice, since the paper's weight is for
    # its own term, and SI units leave the foot term about 1.5 % of the loss.
    sampler_foot_weight: float = 0.5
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

    def data_options(self) -> BVHOptions | None:
        """How a ``bvh`` data set is read (its skeleton map and split rule); ``None`` for the named sets."""
        if self.dataset != "bvh":
            return None
        return BVHOptions(skeleton_map=self.skeleton_map or None, split=self.bvh_split)

    def model_config(self):
        cls = ManifoldConfig if self.kind == "manifold" else SamplerConfig
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(self.model) - known
        if unknown:
            raise TrainingError(f"unknown {cls.__name__} fields: {', '.join(sorted(unknown))}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in self.model.items()})


# --------------------------------------------------------------------------- validation
#
# What the command line checks before any work (:func:`config_from_fields`), so that a typo
# costs one line of error, not a traceback minutes into a run.

# Sizes, counts and periods for which zero or less is no run (a batch of 0, a log every 0 steps).
POSITIVE_FIELDS = frozenset({"batch_size", "window", "window_offset", "sequence_length", "stage1_iterations",
                             "iterations", "min_transition", "max_transition", "lr", "checkpoint_every",
                             "log_every", "lr_reference_batch"})
# Fields whose 0 means "none" or "off" (stage2_iterations 0: stage 1 only; threads 0: as is).
NON_NEGATIVE_FIELDS = frozenset({"seed", "sampler_foot_weight", "stage2_iterations", "ss_epochs", "warmup_epochs", "kl_weight",
                                 "kl_free_bits", "kl_warmup_epochs", "lr_final", "stage2_lr", "max_minutes",
                                 "stop_at_step", "threads"})
SEED_LIMIT = 2**32   # numpy's seeds are below it
CHOICES = {
    "kind": ("manifold", "sampler"),
    "kl_normalisation": ("per_dimension", "untrained"),
    "split": ("standard", "heldout-content"),
    "loss_units": ("si", "cm", "untrained"),
    "precision": ("auto", "float32", "bfloat16"),
    "lr_batch_rule": tuple(LR_BATCH_POWER),
    "sampler_foot_term": ("positions", "rotations"),
    "finetune_statistics": ("keep", "recompute"),
}
# The model's sizes (ManifoldConfig / SamplerConfig fields) for which zero or less is no network.
POSITIVE_MODEL_FIELDS = frozenset({"latent_size", "hidden_size", "experts", "gate_hidden", "encoder_hidden",
                                   "encoding_size", "lstm_size", "time_embedding_size", "context_frames"})

_KINDS_OF_VALUE = {int: "an integer", float: "a number", bool: "true or false", str: "a string",
                   tuple: "a list", dict: "an object ({...})"}


class ConfigError(ValueError):
    """A configuration that cannot run; ``problems`` holds one :class:`FieldProblem` per mistake."""

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("; ".join(problem.text for problem in self.problems))


@dataclass(frozen=True)
class FieldProblem:
    """One mistake: ``field`` is the field it names first (``model.lstm_size`` for a model field)
    and ``text`` says it in one line (``batch_size = 0: expected a positive integer``)."""

    field: str
    text: str


def _shown_value(value) -> str:
    """``value`` as the user typed it (JSON), for a message."""
    try:
        return json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)


def _type_mismatch(value, expected: type) -> str | None:
    """What ``value`` should have been when it is not of the field type ``expected``; else None.
    An integer will do for a float field, a bool never does for a number field."""
    if expected is float:
        fits = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        return None if fits else "a finite number"
    if expected is int:
        fits = isinstance(value, int) and not isinstance(value, bool)
    elif expected is tuple:
        fits = isinstance(value, (list, tuple))
    else:
        fits = isinstance(value, expected)
    return None if fits else _KINDS_OF_VALUE.get(expected, expected.__name__)


def _range_mismatch(name: str, value, expected: type, positive, non_negative) -> str | None:
    """What a number of the field type ``expected`` should have been, by the field's range;
    else None."""
    what = "integer" if expected is int else "number"
    if name in positive and value <= 0:
        return f"a positive {what}"
    if name in non_negative and value < 0:
        return f"an {what} >= 0" if what == "integer" else f"a {what} >= 0"
    if name == "seed" and value >= SEED_LIMIT:
        return f"an integer below 2**32 ({SEED_LIMIT})"
    return None


def _field_problems(values: dict, config_class, prefix="", positive=frozenset(), non_negative=frozenset()):
    """The :class:`FieldProblem` of each entry of ``values`` that is not a field of
    ``config_class``, not of its field's type, or out of its range."""
    hints = typing.get_type_hints(config_class)
    unknown = sorted(set(values) - set(hints))
    if unknown:
        names = ", ".join(prefix + name for name in unknown)
        yield FieldProblem(prefix + unknown[0], f"unknown {config_class.__name__} fields: {names}")
    for name in sorted(set(values) & set(hints)):
        value, shown = values[name], f"{prefix}{name} = {_shown_value(values[name])}"
        expected = _type_mismatch(value, hints[name])
        if expected is None and hints[name] in (int, float):
            expected = _range_mismatch(name, value, hints[name], positive, non_negative)
        if expected is None and name in CHOICES and not prefix and value not in CHOICES[name]:
            expected = "one of " + ", ".join(CHOICES[name])
        if expected is not None:
            yield FieldProblem(prefix + name, f"{shown}: expected {expected}")


def _list_problems(fields: dict):
    """The list-valued fields' problems: their items' types."""
    betas = fields.get("betas")
    if isinstance(betas, (list, tuple)):
        if len(betas) != 2 or any(_type_mismatch(b, float) or not 0 <= b < 1 for b in betas):
            yield FieldProblem("betas", f"betas = {_shown_value(betas)}: expected two numbers in [0, 1), "
                                        "as [0.5, 0.9]")
    model = fields.get("model")
    hidden = model.get("decoder_hidden") if isinstance(model, dict) else None
    if isinstance(hidden, (list, tuple)) and any(_type_mismatch(size, int) or size <= 0 for size in hidden):
        yield FieldProblem("model.decoder_hidden", f"model.decoder_hidden = {_shown_value(hidden)}: "
                                                   "expected a list of positive integers")


def _consistency_problems(config: TrainConfig):
    """The problems between fields, each of which is fine alone."""
    if config.min_transition > config.max_transition:
        yield FieldProblem("min_transition", f"min_transition = {config.min_transition}: expected at most "
                                             f"max_transition ({config.max_transition})")
    if config.kind == "manifold" and 2 * config.sequence_length > config.window:
        yield FieldProblem("sequence_length", f"sequence_length = {config.sequence_length}: expected at most "
                                              f"half the window ({config.window} frames): a window holds two rollouts")
    if config.dataset != "bvh":
        for name, default in (("skeleton_map", ""), ("bvh_split", DEFAULT_SPLIT)):
            if getattr(config, name) != default:
                yield FieldProblem(name, f"{name} = {_shown_value(getattr(config, name))}: only dataset \"bvh\" "
                                         f"reads it (dataset is {_shown_value(config.dataset)})")
    else:
        try:
            parse_split_rule(config.bvh_split)
        except DataError:
            yield FieldProblem("bvh_split", f"bvh_split = {_shown_value(config.bvh_split)}: expected {SPLIT_RULE_FORMS}")
    if not config.init_checkpoint and config.finetune_statistics != "keep":
        yield FieldProblem("finetune_statistics", f"finetune_statistics = {_shown_value(config.finetune_statistics)}: "
                                                  "only a fine-tune (init_checkpoint) reads it")
    context = config.model.get("context_frames", SamplerConfig.context_frames)
    if config.kind == "sampler" and context + config.max_transition + 1 > config.window:
        yield FieldProblem("window", f"window = {config.window}: expected at least context_frames + "
                                     f"max_transition + 1 = {context + config.max_transition + 1} frames")


def config_problems(fields: dict) -> list[FieldProblem]:
    """Every mistake in ``fields`` (TrainConfig fields as JSON gives them): unknown names, wrong
    types, values out of range, fields that contradict each other. Empty when they can run."""
    problems = list(_field_problems(fields, TrainConfig, positive=POSITIVE_FIELDS, non_negative=NON_NEGATIVE_FIELDS))
    model = fields.get("model", {})
    if isinstance(model, dict) and fields.get("kind", "manifold") in CHOICES["kind"]:
        model_class = ManifoldConfig if fields.get("kind", "manifold") == "manifold" else SamplerConfig
        problems += _field_problems(model, model_class, prefix="model.", positive=POSITIVE_MODEL_FIELDS)
    problems += _list_problems(fields)
    if not problems:
        problems += _consistency_problems(_as_config(fields))
    return problems


def _as_config(fields: dict) -> TrainConfig:
    """The :class:`TrainConfig` of valid ``fields`` (JSON lists become the tuples of the fields)."""
    return TrainConfig(**{k: tuple(v) if k == "betas" else v for k, v in fields.items()})


def config_from_fields(fields: dict) -> TrainConfig:
    """The :class:`TrainConfig` of ``fields``, or a :class:`ConfigError` listing every mistake."""
    problems = config_problems(fields)
    if problems:
        raise ConfigError(problems)
    return _as_config(fields)
