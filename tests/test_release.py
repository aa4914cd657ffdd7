"""The released checkpoints are the files their SHA-256 list names, inference weights only, and
each loads into its model."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from motion_transition.util.atomic import file_sha256
from motion_transition.models.checkpoints import load_manifold, load_sampler

ROOT = Path(__file__).resolve().parents[1]
# One list per release folder: checkpoints/<dataset>/ and its variants (heldout-content/, ...).
# checkpoints/training/ holds resumable training state of a run in progress, not releases.
TRAINING = ROOT / "checkpoints" / "training"
RELEASES = sorted(p for p in (ROOT / "checkpoints").rglob("SHA256SUMS") if TRAINING not in p.parents)


def _listed(sums: Path) -> dict[str, str]:
    entries = {}
    for line in sums.read_text().splitlines():
        digest, name = line.split(maxsplit=1)
        entries[name.lstrip("*")] = digest
    return entries


def test_every_released_checkpoint_is_listed_with_its_sha256():
    assert RELEASES, "no checkpoints/<dataset>/SHA256SUMS"
    folders = {sums.parent for sums in RELEASES}
    for checkpoint in (ROOT / "checkpoints").rglob("*.pt"):
        if TRAINING in checkpoint.parents:
            continue
        assert checkpoint.parent in folders, f"{checkpoint} is in no release list"
    for sums in RELEASES:
        listed = _listed(sums)
        on_disk = sorted(p.name for p in sums.parent.glob("*.pt"))
        assert sorted(listed) == on_disk, sums
        for name, digest in listed.items():
            assert file_sha256(sums.parent / name) == digest, f"{sums.parent / name} is not the released file"


@pytest.mark.parametrize("sums", RELEASES, ids=lambda p: p.parent.relative_to(ROOT / "checkpoints").as_posix())
def test_released_checkpoints_hold_inference_weights_only_and_load(sums):
    for name in _listed(sums):
        path = sums.parent / name
        ckpt = torch.load(path, weights_only=True, map_location="cpu")  # plain values only: nothing to allow-list
        assert "optimizer" not in ckpt and "rng" not in ckpt, f"{path} carries training state"
        model = (load_sampler if ckpt["kind"] == "sampler" else load_manifold)(path)
        assert sum(p.numel() for p in model.parameters()) > 0
