"""The manifolds of the paper's Table 1 rows that change the manifold (an auto-encoder, no hip
condition): each is trained once, with the recipe and budget of the manifold it stands in for
(read from that checkpoint's own training config), before the samplers that drive it.

A row's samplers name its checkpoint as their ``manifold_checkpoint``; the sweep calls
:func:`ensure_manifold` first, which trains (or resumes, or finds finished) the manifold there.
Only the model fields the row changes differ from the released manifold's run, so any
difference between the rows is the variant's, not the recipe's.
"""

from __future__ import annotations

from pathlib import Path

from motion_transition.models.checkpoints import safe_load
from motion_transition.training.config import config_from_fields
from motion_transition.training.trainer import train


def manifold_recipe(base_checkpoint, manifold: dict, run_dir, threads: int | None = None) -> dict:
    """The training fields of a manifold variant: those of the run that made ``base_checkpoint``
    (its ``train_config``), with the model fields ``manifold`` changed, ``run_dir`` its own and,
    when given, ``threads``."""
    path = Path(base_checkpoint)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the manifold whose recipe a manifold variant reuses is missing "
                                f"(train it first: notebook 01)")
    recorded = safe_load(path).get("train_config")
    if not isinstance(recorded, dict) or recorded.get("kind") != "manifold":
        raise ValueError(f"{path}: not a manifold checkpoint with its training config")
    fields = {**recorded, "run_dir": str(run_dir), "progress": False, "stop_at_step": 0,
              "model": {**recorded.get("model", {}), **manifold}}
    if threads is not None:
        fields["threads"] = int(threads)
    return fields


def ensure_manifold(base_checkpoint, manifold: dict, checkpoint, threads: int | None = None, data=None) -> Path:
    """Train the manifold variant ``manifold`` (ManifoldConfig fields) whose finished checkpoint
    is ``checkpoint`` (``<run_dir>/checkpoint.pt``), resuming an interrupted run, unless it is
    finished already with these fields; return its path. A run folder whose recorded model
    fields differ is refused, never overwritten. ``data``: the MotionData to train on (read from
    the recipe's ``data_path`` when None)."""
    checkpoint = Path(checkpoint)
    if checkpoint.name != "checkpoint.pt":
        raise ValueError(f"{checkpoint}: a manifold variant's checkpoint is <run folder>/checkpoint.pt")
    fields = manifold_recipe(base_checkpoint, manifold, checkpoint.parent, threads)
    config = config_from_fields(fields)
    if checkpoint.is_file():
        existing = safe_load(checkpoint)
        model = existing.get("train_config", {}).get("model", {})
        if model != fields["model"]:
            raise ValueError(f"{checkpoint}: trained with model fields {model}, not {fields['model']}; "
                             f"move it away to train this variant")
        if int(existing.get("step", 0)) >= config.stage1_iterations + config.stage2_iterations:
            return checkpoint
    result = train(config, data)
    if not result.get("finished"):
        raise RuntimeError(f"{checkpoint}: the manifold variant stopped before its budget ({result})")
    return checkpoint


# A finished manifold variant is kept in the repository, without its optimiser state, so that
# its row's later seeds train on the same manifold when ``build/`` is gone (a new machine):
# ``checkpoints/training/<dataset>/manifolds/<row>/manifold.pt``, listed in the SHA256SUMS beside it.
KEPT_MANIFOLD = "checkpoints/training/{dataset}/manifolds/{row}/manifold.pt"
# What a training checkpoint holds beyond the weights and configs a sampler reads.
TRAINING_ONLY_KEYS = ("optimizer", "rng")


def kept_manifold_path(dataset: str, row: str, root=".") -> Path:
    """Where the finished manifold of Table 1 row ``row`` on ``dataset`` is kept (under ``root``)."""
    return Path(root) / KEPT_MANIFOLD.format(dataset=dataset, row=row)


def keep_manifold(checkpoint, kept) -> str:
    """Write the finished training checkpoint ``checkpoint`` at ``kept`` without its optimiser and
    RNG state, the training file's SHA-256 recorded as ``converted_from_sha256`` (what the samplers
    trained on it record as their manifold), and enter it in the ``SHA256SUMS`` beside it; return
    the kept file's SHA-256. An unfinished run is refused; an existing kept file is replaced only
    by the same manifold."""
    from motion_transition.models import checkpoints
    from motion_transition.util import atomic

    checkpoint, kept = Path(checkpoint), Path(kept)
    state = safe_load(checkpoint)
    recorded = state.get("train_config") or {}
    if state.get("kind") != "manifold" or not isinstance(recorded, dict):
        raise ValueError(f"{checkpoint}: not a manifold training checkpoint")
    total = int(recorded.get("stage1_iterations", 0)) + int(recorded.get("stage2_iterations", 0))
    if int(state.get("step", 0)) < total:
        raise ValueError(f"{checkpoint}: stopped at step {state.get('step')} of {total}; keep a finished manifold only")
    origin = state.get("converted_from_sha256") or atomic.file_sha256(checkpoint)
    if kept.is_file():
        existing = checkpoints.origin_sha256(kept)
        if existing != origin:
            raise ValueError(f"{kept} keeps another manifold (trained as {existing[:12]}..., not {origin[:12]}...); "
                             f"move it away first")
    slim = {key: value for key, value in state.items() if key not in TRAINING_ONLY_KEYS}
    slim["converted_from_sha256"] = origin
    atomic.torch_save(slim, kept)
    return checkpoints.record_release(kept)


def restore_manifold(kept, checkpoint) -> bool:
    """Put the kept manifold ``kept`` (checked against its SHA256SUMS) in place as the run
    folder's ``checkpoint`` when that is missing; True when it was restored. A sampler trained on
    either file records the same manifold (``converted_from_sha256``)."""
    from motion_transition.models import checkpoints
    from motion_transition.util import atomic

    kept, checkpoint = Path(kept), Path(checkpoint)
    if checkpoint.exists() or not kept.is_file():
        return False
    checkpoints.verify_release(kept)
    atomic.write_bytes(checkpoint, kept.read_bytes())
    return True
