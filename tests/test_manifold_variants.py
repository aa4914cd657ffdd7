"""The paper's Table 1 variants of the manifold (``ManifoldConfig``): an auto-encoder (a
deterministic code, no KL) and a VAE whose experts are not fed the hip. Checked by what each must
and must not depend on, and by a short training run of each on the synthetic data."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from motion_transition.models.model import ManifoldConfig, MotionManifold, SamplerConfig, TransitionSampler
from motion_transition.training.trainer import Trainer
from test_rtn import synthetic_skeleton
from test_train import TINY_MANIFOLD, manifold_config

TOY = dict(latent_size=4, hidden_size=16, experts=2, gate_hidden=8)


def _decode(manifold, hip_velocity, z):
    torch.manual_seed(0)
    cond = torch.randn(3, manifold.cond_norm.mean.shape[-1])
    return manifold.decode(cond, hip_velocity, z)


@pytest.mark.parametrize("hip_condition", [True, False])
def test_without_the_hip_condition_the_decoder_ignores_the_next_hip_velocity(hip_condition):
    torch.manual_seed(1)
    manifold = MotionManifold(synthetic_skeleton(), ManifoldConfig(**TOY, hip_condition=hip_condition)).eval()
    z = torch.randn(3, 4)
    slow, fast = torch.zeros(3, 3), torch.full((3, 3), 5.0)
    with torch.no_grad():
        v_slow, r_slow = _decode(manifold, slow, z)
        v_fast, r_fast = _decode(manifold, fast, z)
        v_other, _ = _decode(manifold, slow, z + 1.0)
    same = torch.equal(v_slow, v_fast) and torch.equal(r_slow, r_fast)
    assert same is (not hip_condition)
    assert not torch.equal(v_slow, v_other)  # z still drives it
    # Its first expert layer reads the condition and z only: 3 inputs fewer.
    first = manifold.decoder.layers[0].weight.shape[1]
    assert first == manifold.cond_norm.mean.shape[-1] + 4 + (3 if hip_condition else 0)


def _train(tmp_path, data, model):
    trainer = Trainer(manifold_config(tmp_path, model={**TINY_MANIFOLD, **model}, stage2_iterations=2), data)
    trainer.run()
    with open(tmp_path / "log.csv", newline="") as fh:
        return trainer, list(csv.DictReader(fh))


def test_the_auto_encoder_trains_without_kl_and_codes_deterministically(data, tmp_path):
    trainer, rows = _train(tmp_path / "ae", data, {"variational": False})
    assert all(row["kl"] == "" for row in rows) and all(row["rec"] != "" for row in rows)
    assert all(np.isfinite(float(row["loss"])) for row in rows)
    _, vae_rows = _train(tmp_path / "vae", data, {})
    assert all(row["kl"] != "" for row in vae_rows)


def test_the_fast_steppers_take_the_auto_encoder_and_refuse_the_manifold_without_the_hip():
    from motion_transition.inference.realtime import CompactStepper
    from motion_transition.inference.stepper import FastStepper

    sk = synthetic_skeleton()
    cfg = SamplerConfig(encoder_hidden=16, encoding_size=8, lstm_size=16, decoder_hidden=(16, 8), time_embedding_size=8)
    for stepper in (FastStepper, CompactStepper):
        without_hip = TransitionSampler(sk, MotionManifold(sk, ManifoldConfig(**TOY, hip_condition=False)), cfg)
        with pytest.raises(ValueError, match="hip_condition"):
            stepper(without_hip)
        stepper(TransitionSampler(sk, MotionManifold(sk, ManifoldConfig(**TOY, variational=False)), cfg))


def test_a_manifold_row_trains_its_manifold_once_with_the_recipe_it_stands_in_for(data, tmp_path):
    from motion_transition.models.checkpoints import safe_load
    from motion_transition.study.sweep_manifolds import ensure_manifold
    from motion_transition.study.sweep_variants import PAPER_TABLE_VARIANTS

    base = Trainer(manifold_config(tmp_path / "released"), data)
    base.run()
    target = tmp_path / "manifolds" / "ae" / "checkpoint.pt"
    assert ensure_manifold(base.checkpoint_path, {"variational": False}, target, data=data) == target
    made = safe_load(target)
    recipe, released = made["train_config"], safe_load(base.checkpoint_path)["train_config"]
    # The released run's recipe, the variant's one model field changed.
    assert recipe["model"] == {**released["model"], "variational": False}
    assert {k: v for k, v in recipe.items() if k not in ("model", "run_dir", "progress")} == \
        {k: v for k, v in released.items() if k not in ("model", "run_dir", "progress")}
    stamp = target.stat().st_mtime_ns
    ensure_manifold(base.checkpoint_path, {"variational": False}, target, data=data)  # finished: not again
    assert target.stat().st_mtime_ns == stamp
    with pytest.raises(ValueError, match="model fields"):
        ensure_manifold(base.checkpoint_path, {"hip_condition": False}, target, data=data)
    # The sweep's rows: three seeds on one manifold each.
    rows = [v for v in PAPER_TABLE_VARIANTS if v.manifold]
    assert {v.group for v in rows} == {"ae", "no_hip"} and len(rows) == 6
    assert len({v.parameters["manifold_checkpoint"] for v in rows if v.group == "ae"}) == 1
