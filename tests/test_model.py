"""Tests of :mod:`motion_transition.models.model`: shapes and gradients of every module, the exact
identities the model relies on (gate weights sum to 1, one expert blended by weights equals
one blended by outputs, a still step leaves the pose alone), the hand-checked schedules of the
sampler, and that the manifold decoder stays frozen while a sampler trains.

Networks are built at toy widths on the synthetic (LaFAN1-named, 22-joint) skeleton so that
everything runs in seconds on a CPU.
"""

import math

import pytest
import torch

from motion_transition.data import rotations as rot
from motion_transition.data.datasets import load_motion_data
from motion_transition.data.features import heading, motion_frames, rotation_to_character
from motion_transition.models.model import (PLU, CharacterState, ExpertLayer, ManifoldConfig, MixtureDecoder, MotionManifold,
                                     SamplerConfig, TransitionSampler, advance, condition_inputs, condition_size,
                                     target_noise_scale, time_to_arrival_embedding)
from motion_transition.data.skeleton import Skeleton
from motion_transition.data.synthetic import generate_synthetic
from motion_transition.data.synthetic_body import synthetic_skeleton
from motion_transition.training.config import TrainConfig
from motion_transition.training.trainer import Trainer

TINY_MANIFOLD = dict(latent_size=4, hidden_size=16, experts=3, gate_hidden=8)
TINY_SAMPLER = dict(encoder_hidden=16, encoding_size=8, lstm_size=16, decoder_hidden=(16, 8), time_embedding_size=8)


@pytest.fixture(scope="module")
def skeleton():
    names, parents, offsets = synthetic_skeleton()
    return Skeleton(names=list(names), parents=parents, offsets=offsets)


def random_frames(skeleton, batch=3, length=8, seed=0):
    """MotionFrames of random (valid) rotations and hip positions: enough for shapes."""
    g = torch.Generator().manual_seed(seed)
    quats = rot.quat_normalize(torch.randn(batch, length, skeleton.num_joints, 4, generator=g))
    roots = torch.randn(batch, length, 3, generator=g) * 5.0 + torch.tensor([0.0, 90.0, 0.0])
    return motion_frames(quats, roots, skeleton)


def manifold(skeleton, **overrides):
    torch.manual_seed(0)
    return MotionManifold(skeleton, ManifoldConfig(**{**TINY_MANIFOLD, **overrides}))


def assert_all_have_gradients(module):
    missing = [name for name, p in module.named_parameters() if p.requires_grad and (p.grad is None or not p.grad.abs().sum() > 0)]
    assert not missing, f"no gradient reached: {missing}"


# --- PLU -------------------------------------------------------------------------------------


def test_plu_values_and_slopes():
    x = torch.tensor([-3.0, -1.0, 0.0, 0.5, 1.0, 3.0], requires_grad=True)
    y = PLU()(x)
    # max(0.1 (x + 1) - 1, min(0.1 (x - 1) + 1, x)): identity on [-1, 1], slope 0.1 outside.
    assert torch.allclose(y, torch.tensor([-1.2, -1.0, 0.0, 0.5, 1.0, 1.2]))
    y.sum().backward()
    assert torch.allclose(x.grad[[0, 2, 3, 5]], torch.tensor([0.1, 1.0, 1.0, 0.1]))
    assert PLU()(torch.zeros(2, 5, 7)).shape == (2, 5, 7)


# --- ExpertLayer -----------------------------------------------------------------------------


def test_expert_layer_forward_forms_agree_with_per_expert_linear_maps():
    torch.manual_seed(0)
    layer = ExpertLayer(experts=3, size_in=5, size_out=4)
    x = torch.randn(2, 5)
    out2 = layer(x)
    assert out2.shape == (2, 3, 4)
    expected = torch.stack([x @ layer.weight[e] + layer.bias[e] for e in range(3)], dim=1)
    assert torch.allclose(out2, expected, atol=1e-6)
    # The (B, E, in) form applies expert e to its own input row.
    x3 = torch.randn(2, 3, 5)
    out3 = layer(x3)
    assert out3.shape == (2, 3, 4)
    assert torch.allclose(out3[:, 1], x3[:, 1] @ layer.weight[1] + layer.bias[1], atol=1e-6)
    assert torch.allclose(layer(x[:, None].expand(-1, 3, -1)), out2, atol=1e-6)


def test_expert_layer_blended_is_the_gate_weighted_sum_of_a_linear_layer():
    torch.manual_seed(1)
    layer = ExpertLayer(experts=3, size_in=5, size_out=4)
    x = torch.randn(6, 5)
    gate = torch.softmax(torch.randn(6, 3), -1)
    blended = layer.blended(x, gate)
    assert blended.shape == (6, 4)
    # A single linear layer: blending weights equals blending outputs.
    assert torch.allclose(blended, (gate[..., None] * layer(x)).sum(1), atol=1e-5)


@pytest.mark.parametrize("form", ["forward2", "forward3", "blended"])
def test_expert_layer_gradients(form):
    torch.manual_seed(2)
    layer = ExpertLayer(experts=2, size_in=3, size_out=2)
    x = torch.randn(4, 3, requires_grad=True)
    if form == "forward2":
        out = layer(x)
    elif form == "forward3":
        out = layer(x[:, None].expand(-1, 2, -1))
    else:
        out = layer.blended(x, torch.softmax(torch.randn(4, 2), -1))
    out.pow(2).sum().backward()
    assert_all_have_gradients(layer)
    assert x.grad is not None and x.grad.abs().sum() > 0


# --- MixtureDecoder --------------------------------------------------------------------------


def decoder_inputs(batch=5, cond=11, latent=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(batch, cond, generator=g), torch.randn(batch, 3, generator=g), torch.randn(batch, latent, generator=g)


@pytest.mark.parametrize("blend", ["outputs", "weights"])
@pytest.mark.parametrize("gate_input", ["full", "condition"])
def test_mixture_decoder_shapes_gate_and_gradients(blend, gate_input):
    torch.manual_seed(0)
    cfg = ManifoldConfig(**{**TINY_MANIFOLD, "blend": blend, "gate_input": gate_input})
    decoder = MixtureDecoder(cond=11, latent=4, out=7, cfg=cfg)
    cond, v_h, z = decoder_inputs()
    out, gate = decoder(cond, v_h, z, return_gate=True)
    assert out.shape == (5, 7) and gate.shape == (5, cfg.experts)
    assert torch.all(gate >= 0)
    assert torch.allclose(gate.sum(-1), torch.ones(5), atol=1e-6)
    assert torch.equal(decoder(cond, v_h, z), out)
    (out.pow(2).sum() + gate[:, 0].sum()).backward()
    assert_all_have_gradients(decoder)


def test_blending_weights_equals_blending_outputs_for_one_expert():
    torch.manual_seed(0)
    by_outputs = MixtureDecoder(11, 4, 7, ManifoldConfig(**{**TINY_MANIFOLD, "experts": 1, "blend": "outputs"}))
    by_weights = MixtureDecoder(11, 4, 7, ManifoldConfig(**{**TINY_MANIFOLD, "experts": 1, "blend": "weights"}))
    by_weights.load_state_dict(by_outputs.state_dict())
    inputs = decoder_inputs()
    assert torch.allclose(by_weights(*inputs), by_outputs(*inputs), atol=1e-5)


def test_blending_weights_differs_from_outputs_for_several_experts():
    # The experts' ELUs make the two blends differ: the one-expert identity above is not vacuous.
    torch.manual_seed(0)
    by_outputs = MixtureDecoder(11, 4, 7, ManifoldConfig(**{**TINY_MANIFOLD, "blend": "outputs"}))
    by_weights = MixtureDecoder(11, 4, 7, ManifoldConfig(**{**TINY_MANIFOLD, "blend": "weights"}))
    by_weights.load_state_dict(by_outputs.state_dict())
    inputs = decoder_inputs()
    assert not torch.allclose(by_weights(*inputs), by_outputs(*inputs), atol=1e-5)


# --- MotionManifold --------------------------------------------------------------------------


def test_manifold_encode_decode_shapes_and_gradients(skeleton):
    model = manifold(skeleton)
    frames = random_frames(skeleton)
    cur, nxt = CharacterState.from_frames(frames, 2), CharacterState.from_frames(frames, 3)
    cond, psi = condition_inputs(cur, skeleton)
    cond_next, _ = condition_inputs(nxt, skeleton)
    assert cond.shape == (3, condition_size(skeleton)) == (3, 3 + 18 + 6 + 48) and psi.shape == (3,)
    mu, logvar = model.encode(cond, cond_next)
    assert mu.shape == logvar.shape == (3, 4)
    z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar)
    v_l, dr_l, gate = model.decode(cond, torch.randn(3, 3), z, return_gate=True)
    assert v_l.shape == (3, 6, 3) and dr_l.shape == (3, 8, 6) and gate.shape == (3, 3)
    (v_l.pow(2).sum() + dr_l.pow(2).sum()).backward()
    assert_all_have_gradients(model.encoder)
    assert_all_have_gradients(model.decoder)


def test_manifold_decode_next_returns_the_next_state(skeleton):
    model = manifold(skeleton)
    frames = random_frames(skeleton)
    state = CharacterState.from_frames(frames, 2)
    z = torch.zeros(3, 4, requires_grad=True)
    hip_r6 = rot.matrix_to_sixd(frames.hip_rotation[:, 3])
    nxt = model.decode_next(state, torch.randn(3, 3), hip_r6, z)
    assert nxt.hip_position.shape == (3, 3) and nxt.hip_rotation.shape == (3, 3, 3)
    assert nxt.rot6.shape == (3, skeleton.num_joints, 6)
    assert nxt.lower_positions.shape == nxt.lower_velocity.shape == (3, 6, 3)
    # The upper body is not the manifold's business: kept as it was.
    assert torch.equal(nxt.rot6[:, skeleton.upper], state.rot6[:, skeleton.upper])
    (nxt.lower_positions.sum() + nxt.rot6[:, skeleton.lower].sum()).backward()
    assert z.grad is not None and z.grad.abs().sum() > 0
    assert_all_have_gradients(model.decoder)


def test_advance_with_zero_velocity_and_deltas_keeps_the_pose(skeleton):
    frames = random_frames(skeleton, batch=4)
    state = CharacterState.from_frames(frames, 3)
    psi = heading(state.hip_rotation, skeleton)
    same_hip = rot.matrix_to_sixd(rotation_to_character(state.hip_rotation, psi))
    nxt = advance(state, psi, skeleton, torch.zeros(4, 3), same_hip, torch.zeros(4, 6, 3),
                  state.rot6[:, skeleton.lower], state.rot6[:, skeleton.upper])
    assert torch.allclose(nxt.hip_position, state.hip_position)
    assert torch.allclose(nxt.hip_rotation, state.hip_rotation, atol=1e-5)
    assert torch.allclose(nxt.rot6, state.rot6, atol=1e-5)
    assert torch.allclose(nxt.lower_positions, state.lower_positions)
    assert torch.count_nonzero(nxt.hip_velocity) == 0 and torch.count_nonzero(nxt.lower_velocity) == 0


# --- the sampler's schedules -----------------------------------------------------------------


def test_target_noise_scale_at_hand_checked_points():
    dt = torch.tensor([0.0, 5.0, 17.5, 30.0, 100.0])
    assert torch.allclose(target_noise_scale(dt, t_zero=5.0, t_period=30.0), torch.tensor([0.0, 0.0, 0.5, 1.0, 1.0]))


def test_time_to_arrival_embedding_of_known_dt():
    size = 8
    at_zero = time_to_arrival_embedding(0.0, size)
    assert torch.allclose(at_zero, torch.tensor([0.0, 1.0] * (size // 2)))  # sin 0, cos 0, ...
    at_one = time_to_arrival_embedding(1.0, size)
    assert math.isclose(float(at_one[0]), math.sin(1.0), rel_tol=1e-6)
    assert math.isclose(float(at_one[1]), math.cos(1.0), rel_tol=1e-6)
    second = 1.0 / 10000 ** (2 / size)   # k = 1: dt / 10000^(2k/d)
    assert math.isclose(float(at_one[2]), math.sin(second), rel_tol=1e-6)
    assert math.isclose(float(at_one[3]), math.cos(second), rel_tol=1e-6)


def test_time_to_arrival_embedding_clamp_batch_and_padding():
    far, at_clamp = time_to_arrival_embedding(100.0, 8, clamp=30.0), time_to_arrival_embedding(30.0, 8)
    assert torch.allclose(far, at_clamp)
    assert not torch.allclose(time_to_arrival_embedding(100.0, 8), at_clamp)  # clamp 0: no clamp
    batch = time_to_arrival_embedding(torch.tensor([0.0, 1.0, 100.0]), 8, total_size=12, clamp=30.0)
    assert batch.shape == (3, 12)
    assert torch.count_nonzero(batch[:, 8:]) == 0
    assert torch.allclose(batch[2, :8], at_clamp)


# --- TransitionSampler -----------------------------------------------------------------------


@pytest.fixture()
def sampler(skeleton):
    torch.manual_seed(0)
    return TransitionSampler(skeleton, manifold(skeleton), SamplerConfig(**{**TINY_SAMPLER, "context_frames": 3}))


def test_sampler_step_shapes(sampler, skeleton):
    frames = random_frames(skeleton, batch=3, length=12)
    state, target = CharacterState.from_frames(frames, 2), CharacterState.from_frames(frames, 10)
    hidden = sampler.initial_hidden(3)
    nxt, (h, c), z = sampler.step(state, target, torch.full((3,), 8.0), hidden)
    assert h.shape == c.shape == (3, 16)
    assert z.shape == (3, 4) and torch.all(z.abs() <= sampler.cfg.z_scale)
    assert nxt.rot6.shape == (3, skeleton.num_joints, 6) and nxt.lower_positions.shape == (3, 6, 3)
    teacher = CharacterState.from_frames(frames, 3)
    given, _, _ = sampler.step(state, target, 8.0, hidden, teacher=teacher)
    assert given is teacher
    # Noise, at 8 frames to go (lambda = 0.12), changes the prediction; none at 5 or fewer.
    noise = sampler.draw_noise(3, torch.Generator().manual_seed(0))
    assert noise.shape == (3, 2, 8)
    noisy, _, _ = sampler.step(state, target, 8.0, hidden, noise=noise)
    assert not torch.allclose(noisy.lower_positions, nxt.lower_positions)
    quiet, _, _ = sampler.step(state, target, 5.0, hidden, noise=noise)
    clean, _, _ = sampler.step(state, target, 5.0, hidden)
    assert torch.allclose(quiet.lower_positions, clean.lower_positions)


def test_sampler_rollout_shapes_and_gradients(sampler, skeleton):
    frames = random_frames(skeleton, batch=2, length=10)
    n, target_index = 4, 3 + 4
    states = sampler.rollout(frames, n, target_index)
    assert len(states) == n + 1
    assert len(sampler.rollout(frames, n, target_index, include_target=False)) == n
    loss = sum(s.lower_positions.pow(2).mean() + s.rot6.pow(2).mean() for s in states)
    loss.backward()
    for name, p in sampler.named_parameters():
        if name.startswith("manifold."):
            assert not p.requires_grad and p.grad is None, name
    own = [m for name, m in sampler.named_children() if name != "manifold"]
    for module in own:
        assert_all_have_gradients(module)


def test_the_legs_depend_on_the_latent_and_the_override_replaces_it(sampler, skeleton):
    # The mechanism the sampler steers by: the decoder feeds z to every expert layer, so a
    # different z gives other legs; the analysis override must really replace the chosen z.
    frames = random_frames(skeleton, batch=2, length=12)
    state, target = CharacterState.from_frames(frames, 2), CharacterState.from_frames(frames, 10)
    hidden = sampler.initial_hidden(2)
    with torch.no_grad():
        own, _, z = sampler.step(state, target, 8.0, hidden)
        sampler.latent_override = "zeros"
        zeroed, _, z0 = sampler.step(state, target, 8.0, hidden)
        sampler.latent_override = "prior"
        torch.manual_seed(1)
        drawn, _, zp = sampler.step(state, target, 8.0, hidden)
    sampler.latent_override = None
    assert torch.equal(z0, torch.zeros_like(z)) and not torch.allclose(zp, z)
    for other in (zeroed, drawn):
        assert not torch.allclose(other.lower_positions, own.lower_positions)
        assert torch.equal(other.rot6[:, skeleton.upper], own.rot6[:, skeleton.upper])  # z moves the legs only


def test_sampler_train_mode_keeps_the_manifold_in_eval(sampler):
    sampler.train()
    assert sampler.training and not sampler.manifold.training


# --- the decoder stays frozen while a sampler trains -----------------------------------------


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    base = tmp_path_factory.mktemp("synthetic")
    generate_synthetic(base / "set", clips_per_subject=1, frames_per_clip=200)
    return load_motion_data("synthetic", base / "set", cache_dir=base / "cache")


def test_manifold_weights_do_not_change_while_the_sampler_trains(tiny_data, tmp_path):
    manifold_run = TrainConfig(kind="manifold", run_dir=str(tmp_path / "manifold"), batch_size=4, stage1_iterations=1,
                               stage2_iterations=0, progress=False, model=TINY_MANIFOLD)
    Trainer(manifold_run, tiny_data).run()
    sampler_run = TrainConfig(kind="sampler", run_dir=str(tmp_path / "sampler"), batch_size=2, iterations=2,
                              manifold_checkpoint=str(tmp_path / "manifold" / "checkpoint.pt"), lr=1e-3, lr_final=1e-3,
                              betas=(0.9, 0.999), progress=False, model=TINY_SAMPLER)
    trainer = Trainer(sampler_run, tiny_data)
    frozen_before = {k: v.clone() for k, v in trainer.model.manifold.state_dict().items()}
    own_before = {k: v.clone() for k, v in trainer.model.named_parameters() if not k.startswith("manifold.")}
    optimised = {id(p) for group in trainer.optimizer.param_groups for p in group["params"]}
    assert not any(id(p) in optimised for p in trainer.model.manifold.parameters())
    trainer.run()
    assert trainer.step == 2
    for k, v in trainer.model.manifold.state_dict().items():
        assert torch.equal(v, frozen_before[k]), f"manifold {k} changed"
    own_after = dict(trainer.model.named_parameters())
    changed = [k for k, v in own_before.items() if not torch.equal(own_after[k], v)]
    assert "head.weight" in changed and "lstm.weight_ih" in changed, changed
