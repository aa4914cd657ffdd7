"""Fine-tuning a run from released or trained weights (``TrainConfig.init_checkpoint``).

A fine-tune is a normal run (its own ``run_dir``, ``log.csv``, checkpoints carrying their config
and step, resumed from its own ``checkpoint.pt``) whose network starts from the weights of a
checkpoint of the same kind instead of a random initialisation:

* **What is read.** The init file goes through the project's safe reader
  (:func:`motion_transition.models.checkpoints.read_checkpoint`: ``SHA256SUMS`` checked where
  it lists the file, ``torch.load(weights_only=True)``, no code unpickled); a checkpoint of the
  other kind is refused in one line.
* **Same skeleton or refuse.** Before any training the data set's skeleton is compared with the
  checkpoint's: joint names, parents, leg joints and bone lengths (to the tolerance of
  :func:`motion_transition.data.skeleton.bone_length_difference`); any difference is one line
  naming the joints. Data of another skeleton trains from scratch (``init_checkpoint`` empty).
* **Architecture.** The model fields are the checkpoint's; a ``model`` field the run gives must
  agree with them (a fine-tune cannot resize a network).
* **Step, optimiser, schedule.** The step counter starts at 0 (the init's own step is recorded,
  not continued), the optimiser is new, and the run's schedule and budget (``iterations`` or
  ``stage1_iterations + stage2_iterations``, ``max_minutes``, ``stop_at_step``) apply as to any
  run. The loss scales (the manifold's untrained values) are the init checkpoint's, so that the
  terms weigh what they weighed when it was trained; a pretrained network's own values would
  be no "untrained" scale.
* **Statistics** (``finetune_statistics``). ``"keep"`` (default): the z-scoring mean/std are the
  init checkpoint's, the released normalisation, so the weights see their inputs scaled as they
  were trained. ``"recompute"``: from this run's training windows, as from scratch.
* **The sampler's manifold.** A sampler fine-tune runs on ``manifold_checkpoint`` when given (a
  manifold fine-tuned on the same data, say), else on the init sampler's own manifold. The given
  manifold must have the init sampler's manifold configuration and, under ``"keep"``, its
  normalisation too (a manifold fine-tuned with ``"keep"`` has it); otherwise it is refused.
* **Record.** What the run started from (path, SHA-256, kind, step, data set, the statistics
  policy and the sampler's manifold) is written to ``<run_dir>/finetune.json``, carried by every
  checkpoint and release it writes (``"init"``), and returned in the run's outcome.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import torch

from motion_transition.data.skeleton import Skeleton, hierarchy_difference
from motion_transition.models import checkpoints
from motion_transition.models.checkpoints import CheckpointError
from motion_transition.models.model import ManifoldConfig, MotionManifold, SamplerConfig, Standardizer
from motion_transition.training.config import CHOICES, TrainConfig, TrainingError
from motion_transition.util import atomic

RECORD_FILE = "finetune.json"
STATISTICS_NOTE = {"keep": "the init checkpoint's z-scoring mean/std (the released normalisation)",
                   "recompute": "recomputed from this run's training windows"}
STEP_NOTE = "the step counter starts at 0; the init checkpoint's own step is init.step"


@dataclass
class FineTune:
    """Where a fine-tune starts: ``source`` is the checkpoint its architecture (and a sampler's
    own manifold) comes from, the init checkpoint on a fresh start and the run's own checkpoint
    on a resume (whose ``init`` is then ``None``: the init file is not read again)."""

    config: TrainConfig          # the run's config with the model fields resolved
    source: dict
    init: dict | None
    record: dict

    @property
    def resuming(self) -> bool:
        return self.init is None


def _json(value):
    return json.loads(json.dumps(value))


def skeleton_difference(skeleton: Skeleton, expected: Skeleton) -> str | None:
    """``None`` when ``skeleton`` (the data's) is ``expected`` (a checkpoint's) as far as a network
    trained on one can run on the other; else what differs, in one line naming the joints:
    joints one lacks, the same joints in another order, another parent, other leg joints, or
    bone lengths outside the tolerance of :func:`~motion_transition.data.skeleton.bone_length_difference`."""
    lacks = [n for n in expected.names if n not in skeleton.names]
    extra = [n for n in skeleton.names if n not in expected.names]
    if lacks or extra:
        parts = ([f"the checkpoint's joint(s) {', '.join(map(repr, lacks))} missing from the data"] if lacks else []) + \
                ([f"joint(s) {', '.join(map(repr, extra))} the checkpoint does not have"] if extra else [])
        return "; ".join(parts)
    if skeleton.names != expected.names:
        moved = [n for n, m in zip(skeleton.names, expected.names) if n != m]
        return f"the same joints in another order (joint(s) {', '.join(map(repr, moved[:5]))} out of place)"
    difference = hierarchy_difference(skeleton, expected)
    if difference:
        return difference
    if list(skeleton.lower) != list(expected.lower):
        return (f"other leg joints: {', '.join(skeleton.names[j] for j in skeleton.lower)}, the checkpoint's "
                f"{', '.join(expected.names[j] for j in expected.lower)} (a skeleton map?)")
    return None


def _read_init(config: TrainConfig) -> tuple[dict, str]:
    """The init checkpoint of ``config`` and its SHA-256; one-line :class:`TrainingError` otherwise."""
    try:
        ckpt = checkpoints.read_checkpoint(config.init_checkpoint, config.kind)
    except CheckpointError as err:
        raise TrainingError(f"init_checkpoint: {err}; a {config.kind} run starts from a {config.kind} checkpoint "
                            f"of the same skeleton") from None
    return ckpt, atomic.file_sha256(config.init_checkpoint)


def _check_skeleton(skeleton: Skeleton, ckpt: dict, config: TrainConfig) -> None:
    try:
        expected = Skeleton.from_dict(ckpt["skeleton"])
    except Exception as err:  # a hand-edited skeleton fails in from_dict's own checks
        raise TrainingError(f"init_checkpoint {config.init_checkpoint}: its skeleton cannot be rebuilt "
                            f"({type(err).__name__}: {err})") from None
    difference = skeleton_difference(skeleton, expected)
    if difference:
        raise TrainingError(f"init_checkpoint {config.init_checkpoint} was trained on another skeleton than the data "
                            f"set's ({config.dataset} at {config.data_path}): {difference}; a fine-tune needs the "
                            f"checkpoint's skeleton, so train this data from scratch (init_checkpoint empty)")


def _model_fields(config: TrainConfig, stored: dict, where: str) -> dict:
    """The run's model fields: the checkpoint's (``stored``), with which every field ``config``
    gives must agree; a field the checkpoint predates takes its default, and must too."""
    cls = ManifoldConfig if config.kind == "manifold" else SamplerConfig
    fields = {f.name: f for f in dataclasses.fields(cls)}
    model = {k: v for k, v in _json(stored).items() if k in fields}
    unknown = sorted(set(config.model) - set(fields))
    if unknown:
        raise TrainingError(f"unknown {cls.__name__} fields: {', '.join(unknown)}")
    differ = []
    for name, value in _json(config.model).items():
        field = fields[name]
        default = field.default if field.default is not dataclasses.MISSING else field.default_factory()
        if value != model.get(name, _json(default)):
            differ.append(f"model.{name} = {json.dumps(value)} (the checkpoint's: {json.dumps(model.get(name, default))})")
    if differ:
        raise TrainingError(f"{where} fixes the network, and the run asks another: {'; '.join(differ)}; "
                            f"a fine-tune keeps the checkpoint's model fields (leave them out)")
    return model


def start(config: TrainConfig, skeleton: Skeleton, checkpoint_path: Path) -> FineTune | None:
    """The fine-tune of ``config`` (``None`` when it trains from scratch), checked before any
    training: on a fresh start the init checkpoint is read, refused when of the other kind or of
    another skeleton than ``skeleton`` (the data's); on a resume (``checkpoint_path`` exists) the
    run's own checkpoint gives the architecture, and it must be a fine-tune of the same file."""
    if not config.init_checkpoint:
        return None
    if config.finetune_statistics not in CHOICES["finetune_statistics"]:
        raise TrainingError(f"finetune_statistics must be one of {', '.join(CHOICES['finetune_statistics'])}, "
                            f"not {config.finetune_statistics!r}")
    checkpoint_path = Path(checkpoint_path)
    if checkpoint_path.exists():
        try:
            own = checkpoints.safe_load(checkpoint_path, what="training checkpoint")
        except CheckpointError as err:
            raise TrainingError(str(err)) from None
        started = own.get("train_config", {}).get("init_checkpoint", "")
        if started != config.init_checkpoint:
            was = f"a fine-tune of {started}" if started else "a run from scratch"
            raise TrainingError(f"{checkpoint_path} is {was}, not of {config.init_checkpoint}; use another run_dir "
                                f"or the same init_checkpoint")
        if not isinstance(own.get("init"), dict):
            raise TrainingError(f"{checkpoint_path} names init_checkpoint {started} but holds no record of it "
                                f"(no 'init' entry); use another run_dir")
        model = _model_fields(config, own["model_config"], str(checkpoint_path))
        return FineTune(dataclasses.replace(config, model=model), own, None, own["init"])
    ckpt, sha256 = _read_init(config)
    _check_skeleton(skeleton, ckpt, config)
    model = _model_fields(config, ckpt["model_config"], f"init_checkpoint {config.init_checkpoint}")
    record = {"path": str(config.init_checkpoint), "sha256": sha256, "kind": ckpt["kind"],
              "step": int(ckpt.get("step", 0)), "dataset": str(ckpt.get("dataset", "")),
              "statistics": config.finetune_statistics, "statistics_are": STATISTICS_NOTE[config.finetune_statistics],
              "step_counter": STEP_NOTE}
    if isinstance(ckpt.get("converted_from_sha256"), str):
        record["origin_sha256"] = ckpt["converted_from_sha256"]
    if isinstance(ckpt.get("init"), dict):   # the init was a fine-tune itself
        record["started_from"] = _json(ckpt["init"])
    return FineTune(dataclasses.replace(config, model=model), ckpt, ckpt, record)


def own_manifold(finetune: FineTune) -> MotionManifold:
    """The manifold a sampler fine-tune without ``manifold_checkpoint`` runs on: the one its
    source checkpoint carries (the init sampler's, or on a resume the run's own)."""
    ckpt, path = finetune.source, finetune.record["path"]
    try:
        manifold = MotionManifold(Skeleton.from_dict(ckpt["skeleton"]),
                                  checkpoints.config_from(ManifoldConfig, ckpt["manifold_config"], path, "manifold_config"))
        checkpoints.load_weights(path, manifold, ckpt["manifold"], "manifold")
    except CheckpointError as err:
        raise TrainingError(str(err)) from None
    return manifold.eval()


def normalisation(state: dict, module: torch.nn.Module) -> dict:
    """The entries of ``state`` (a state dict of ``module``) that are z-scoring statistics: the
    buffers of ``module``'s :class:`~motion_transition.models.model.Standardizer` layers."""
    names = [f"{name}.{buffer}" for name, layer in module.named_modules() if isinstance(layer, Standardizer)
             for buffer, _ in layer.named_buffers(recurse=False)]
    return {name: state[name] for name in names if name in state}


def check_manifold(manifold: MotionManifold, finetune: FineTune, config: TrainConfig) -> None:
    """Refuse a ``manifold_checkpoint`` a sampler fine-tune cannot run on: another manifold
    configuration than the init sampler's manifold, or under ``"keep"`` another normalisation
    (the kept sampler statistics go with the init sampler's manifold's)."""
    if finetune.resuming:
        return
    stored = {k: v for k, v in _json(finetune.init["manifold_config"]).items()
              if k in {f.name for f in dataclasses.fields(ManifoldConfig)}}
    ours = _json(dataclasses.asdict(manifold.cfg))
    differ = sorted(k for k in ours if ours[k] != stored.get(k, ours[k]))
    if differ:
        raise TrainingError(f"manifold_checkpoint {config.manifold_checkpoint} is another network than the manifold of "
                            f"init_checkpoint {config.init_checkpoint} ({', '.join(differ)} differ); give the manifold it "
                            f"was trained with, or one fine-tuned from it, or leave manifold_checkpoint empty")
    if config.finetune_statistics != "keep":
        return
    ours, theirs = normalisation(manifold.state_dict(), manifold), normalisation(finetune.init["manifold"], manifold)
    differ = sorted({k.split(".")[0] for k in ours if k not in theirs or not torch.equal(ours[k].cpu(), theirs[k].cpu())})
    if differ:
        raise TrainingError(f"manifold_checkpoint {config.manifold_checkpoint} has another normalisation "
                            f"({', '.join(differ)}) than the manifold of init_checkpoint {config.init_checkpoint}, "
                            f"whose sampler statistics finetune_statistics=\"keep\" keeps; give a manifold fine-tuned "
                            f"with finetune_statistics=\"keep\", or set finetune_statistics=\"recompute\"")


def manifold_record(config: TrainConfig, record: dict) -> dict:
    """What a sampler fine-tune's manifold is: the path and SHA-256 of ``manifold_checkpoint``, or
    the init sampler's own."""
    if config.manifold_checkpoint:
        return {"path": str(config.manifold_checkpoint), "sha256": atomic.file_sha256(config.manifold_checkpoint)}
    return {"path": f"{record['path']} (the init sampler's own manifold)", "sha256": record["sha256"]}


def load_init_weights(model: torch.nn.Module, finetune: FineTune, kind: str) -> None:
    """Copy the init checkpoint's weights and statistics into ``model`` (a sampler's own weights
    only: its manifold is loaded apart), every tensor checked by
    :func:`~motion_transition.models.checkpoints.load_weights`."""
    try:
        checkpoints.load_weights(finetune.record["path"], model, finetune.init["model"], "model",
                                 ignore_prefix="manifold." if kind == "sampler" else "")
    except CheckpointError as err:
        raise TrainingError(str(err)) from None


def write_record(run_dir: Path, record: dict) -> None:
    """``<run_dir>/finetune.json``: what the run started from."""
    atomic.write_text(Path(run_dir) / RECORD_FILE, json.dumps(record, indent=1))
