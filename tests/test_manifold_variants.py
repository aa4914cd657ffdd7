"""The paper's variants of the manifold (``ManifoldConfig``): an auto-encoder (a deterministic
code, no KL), a VAE whose experts are not fed the hip (Table 1), a full-body manifold (Table 2) and
a rotation-based lower body (Table 1). Checked by what each must and must not depend on, by legs
computed by hand, and by a short training run of each on the synthetic data."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from motion_transition.models.model import ManifoldConfig, MotionManifold, SamplerConfig, TransitionSampler
from motion_transition.training.trainer import Trainer
from test_rtn import _identity_state, synthetic_skeleton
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
    assert {v.group for v in rows} == {"ae", "no_hip", "full_body", "rotation_legs"} and len(rows) == 12
    assert {v.group: v.manifold for v in rows}["rotation_legs"] == {"lower_body": "rotations"}
    assert len({v.parameters["manifold_checkpoint"] for v in rows if v.group == "ae"}) == 1



def test_a_kept_manifold_restores_where_the_build_folder_is_gone(data, tmp_path):
    """A finished manifold row kept in the repository (weights and configs, no optimiser) comes
    back in place of its lost run folder, and the samplers trained on either name one manifold."""
    from motion_transition.models.checkpoints import CheckpointError, origin_sha256, safe_load
    from motion_transition.study.sweep_manifolds import ensure_manifold, keep_manifold, restore_manifold
    from motion_transition.util.atomic import file_sha256

    base = Trainer(manifold_config(tmp_path / "released"), data)
    base.run()
    trained = tmp_path / "build" / "manifolds" / "ae" / "checkpoint.pt"
    ensure_manifold(base.checkpoint_path, {"variational": False}, trained, data=data)
    kept = tmp_path / "checkpoints" / "ae" / "manifold.pt"
    digest = keep_manifold(trained, kept)
    assert digest == file_sha256(kept) and (kept.parent / "SHA256SUMS").read_text() == f"{digest}  manifold.pt\n"
    slim, full = safe_load(kept), safe_load(trained)
    assert "optimizer" in full and "optimizer" not in slim and "rng" not in slim
    assert all(torch.equal(slim["model"][k], full["model"][k]) for k in full["model"])
    assert origin_sha256(kept) == file_sha256(trained)

    lost = tmp_path / "new-machine" / "manifolds" / "ae" / "checkpoint.pt"
    assert restore_manifold(kept, lost) and not restore_manifold(kept, lost)  # only where it is missing
    stamp = lost.stat().st_mtime_ns
    # Finished with the row's fields: nothing trains again, and it names the trained manifold.
    ensure_manifold(base.checkpoint_path, {"variational": False}, lost, data=data)
    assert lost.stat().st_mtime_ns == stamp and origin_sha256(lost) == file_sha256(trained)

    # Another manifold is not kept over it; an altered kept file is refused; so is an unfinished run.
    other = tmp_path / "build" / "manifolds" / "no_hip" / "checkpoint.pt"
    ensure_manifold(base.checkpoint_path, {"hip_condition": False}, other, data=data)
    with pytest.raises(ValueError, match="keeps another manifold"):
        keep_manifold(other, kept)
    kept.write_bytes(kept.read_bytes() + b"\0")
    with pytest.raises(CheckpointError, match="SHA-256"):
        restore_manifold(kept, tmp_path / "elsewhere" / "checkpoint.pt")
    unfinished = safe_load(trained)
    unfinished["step"] = 1
    torch.save(unfinished, tmp_path / "unfinished.pt")
    with pytest.raises(ValueError, match="stopped at step 1"):
        keep_manifold(tmp_path / "unfinished.pt", tmp_path / "kept2" / "manifold.pt")

# --- the full-body manifold (Table 2) and the rotation-based lower body (Table 1) ----------------

SAMPLER = SamplerConfig(encoder_hidden=16, encoding_size=8, lstm_size=16, decoder_hidden=(16, 8), time_embedding_size=8)
IDENTITY_6D = torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
# 90 degrees about x: columns (1, 0, 0) and (0, 0, 1), minus the identity's (1, 0, 0), (0, 1, 0).
QUARTER_TURN_X_CHANGE = torch.tensor([0.0, 0.0, 0.0, 0.0, -1.0, 1.0])
QUARTER_TURN_X = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _fixed_output(manifold: MotionManifold, output: torch.Tensor) -> MotionManifold:
    """``manifold`` whose decoder outputs ``output`` whatever its input: every expert's last layer
    zero weights and that bias (the gate's weights sum to one), the output z-scoring the identity."""
    last = manifold.decoder.layers[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(output.expand_as(last.bias))
    return manifold.eval()


def _chain(skeleton, turned: dict) -> torch.Tensor:
    """Positions (J, 3) of the identity pose at the origin with the joints ``turned`` given local
    rotation matrices, by walking the hierarchy by hand."""
    offsets = torch.as_tensor(skeleton.offsets, dtype=torch.float32)
    world, position = {0: torch.eye(3)}, {0: torch.zeros(3)}
    for j in range(1, skeleton.num_joints):  # parents come before their children
        parent = skeleton.parents[j]
        position[j] = position[parent] + world[parent] @ offsets[j]
        world[j] = world[parent] @ turned.get(j, torch.eye(3))
    return torch.stack([position[j] for j in range(skeleton.num_joints)])


@pytest.mark.parametrize("body, lower_body", [("lower", "positions"), ("lower", "rotations"), ("full", "positions")])
def test_the_condition_holds_what_each_manifold_represents(body, lower_body):
    sk = synthetic_skeleton()
    manifold = MotionManifold(sk, ManifoldConfig(**TOY, body=body, lower_body=lower_body))
    n_l, n_p, n_u = len(sk.lower), len(sk.lower_positional), len(sk.upper)
    expected = 3 + (3 * n_p if lower_body == "positions" else 0) + 6 + 6 * n_l + (6 * n_u if body == "full" else 0)
    state = _identity_state(sk, batch=2)
    cond, _ = manifold.condition(state)
    assert cond.shape == (2, expected) == (2, manifold.cond_norm.mean.shape[-1])
    moved_legs = _identity_state(sk, batch=2)
    moved_legs.lower_velocity += 3.0
    turned_arm = _identity_state(sk, batch=2)
    turned_arm.rot6[:, sk.upper[-1]] += QUARTER_TURN_X_CHANGE
    assert torch.equal(cond, manifold.condition(moved_legs)[0]) is (lower_body == "rotations")
    assert torch.equal(cond, manifold.condition(turned_arm)[0]) is (body == "lower")
    # The decoder's output: leg velocities only where the legs are positions, ṙ_U only for the full body.
    assert manifold.out_norm.mean.shape[-1] == (3 * n_p if lower_body == "positions" else 0) + \
        6 * (n_l + (n_u if body == "full" else 0))


def test_a_rotation_based_lower_body_draws_the_legs_by_forward_kinematics():
    """A decoder that outputs a fixed change (the left knee bent 90 degrees about x): the next
    frame's leg positions must be the chain computed by hand with that knee turned, and their
    velocities the displacement from the frame before."""
    sk = synthetic_skeleton()
    knee = sk.lower[1]
    output = torch.zeros(6 * len(sk.lower))
    slot = sk.lower.index(knee)
    output[6 * slot: 6 * (slot + 1)] = QUARTER_TURN_X_CHANGE
    manifold = _fixed_output(MotionManifold(sk, ManifoldConfig(**TOY, lower_body="rotations")), output)
    state = _identity_state(sk)
    with torch.no_grad():
        nxt = manifold.decode_next(state, torch.tensor([[2.0, 0.0, 0.0]]), IDENTITY_6D[None], torch.zeros(1, 4))
    expected = _chain(sk, {knee: QUARTER_TURN_X})[sk.lower_positional]
    assert torch.allclose(nxt.lower_positions[0], expected, atol=1e-4)
    assert torch.allclose(nxt.lower_velocity, nxt.lower_positions - state.lower_positions)
    assert torch.allclose(nxt.hip_position, torch.tensor([[2.0, 0.0, 0.0]]), atol=1e-5)


def test_a_full_body_manifold_makes_the_upper_body_and_the_sampler_chooses_only_z_and_the_hip():
    sk = synthetic_skeleton()
    n_l, n_u = len(sk.lower), len(sk.upper)
    arm = sk.upper[-1]
    output = torch.zeros(3 * len(sk.lower_positional) + 6 * (n_l + n_u))  # leg velocities, then ṙ_L, ṙ_U
    output[-6:] = QUARTER_TURN_X_CHANGE  # the last upper joint's change
    manifold = _fixed_output(MotionManifold(sk, ManifoldConfig(**TOY, body="full")), output)
    state = _identity_state(sk)
    hip = (torch.zeros(1, 3), IDENTITY_6D[None])
    with torch.no_grad():
        mine = manifold.decode_next(state, *hip, torch.zeros(1, 4))
        offered = state.rot6[:, sk.upper] + 5.0  # a sampler's upper body: a full-body manifold ignores it
        ignored = manifold.decode_next(state, *hip, torch.zeros(1, 4), upper_rot6=offered)
    assert torch.allclose(mine.rot6[0, arm], IDENTITY_6D + QUARTER_TURN_X_CHANGE)
    assert torch.equal(mine.rot6, ignored.rot6)
    sampler = TransitionSampler(sk, manifold, SAMPLER)
    method = TransitionSampler(sk, MotionManifold(sk, ManifoldConfig(**TOY)), SAMPLER)
    assert sampler.head.out_features == 4 + 3 + 6 == method.head.out_features - 6 * n_u
    with torch.no_grad():
        nxt, _, _ = sampler.eval().step(state, _identity_state(sk), torch.tensor([10.0]), sampler.initial_hidden(1))
    assert torch.allclose(nxt.rot6[0, arm], IDENTITY_6D + QUARTER_TURN_X_CHANGE, atol=1e-5)


def test_unknown_manifold_layouts_are_refused_by_name():
    with pytest.raises(ValueError, match="body"):
        ManifoldConfig(body="upper")
    with pytest.raises(ValueError, match="lower_body"):
        ManifoldConfig(lower_body="quaternions")


@pytest.mark.parametrize("model", [{"body": "full"}, {"lower_body": "rotations"}])
def test_the_fast_steppers_refuse_the_other_manifolds(model):
    from motion_transition.inference.realtime import CompactStepper
    from motion_transition.inference.stepper import FastStepper

    sk = synthetic_skeleton()
    sampler = TransitionSampler(sk, MotionManifold(sk, ManifoldConfig(**TOY, **model)), SAMPLER)
    for stepper in (FastStepper, CompactStepper):
        with pytest.raises(ValueError, match=next(iter(model))):
            stepper(sampler)


@pytest.mark.parametrize("model", [{"body": "full"}, {"lower_body": "rotations"}])
def test_the_other_manifolds_and_their_samplers_train(data, tmp_path, model):
    from motion_transition.training.config import TrainConfig

    trainer, rows = _train(tmp_path / "manifold", data, model)
    assert all(np.isfinite(float(row["loss"])) and row["rec"] != "" for row in rows)
    stage2 = [row for row in rows if row["foot"] != ""]
    assert stage2, "stage 2 adds the foot term"
    # Forward kinematics keeps the bones: the rotation-based manifold has no bone term.
    assert all((row["bone"] == "") is ("lower_body" in model) for row in stage2)
    sampler = Trainer(TrainConfig(kind="sampler", run_dir=str(tmp_path / "sampler"), batch_size=4, iterations=2,
                                  manifold_checkpoint=str(tmp_path / "manifold" / "checkpoint.pt"), progress=False,
                                  log_every=1, model=dict(encoder_hidden=16, encoding_size=8, lstm_size=16,
                                                          decoder_hidden=(16, 8), time_embedding_size=8)), data)
    sampler.run()
    assert sampler.step == 2
    with open(tmp_path / "sampler" / "log.csv", newline="") as fh:
        assert all(np.isfinite(float(row["loss"])) for row in csv.DictReader(fh))
