"""Tests of the training recipe against hand computation on tiny tensors: each loss term, the
weights and normalisations that combine them, the learning-rate, batch-size and
scheduled-sampling schedules, and the fused sampler step against the per-frame loop."""

import math

import pytest
import torch

from motion_transition.models.model import CharacterState
from motion_transition.training.config import CENTIMETRES_PER_METRE, TrainConfig
from motion_transition.training.trainer import Trainer
from motion_transition.training.losses import foot_loss, kl_loss, kl_per_dimension, stack_states

TOY_MANIFOLD = dict(latent_size=4, hidden_size=16, experts=2, gate_hidden=8)
TOY_SAMPLER = dict(encoder_hidden=16, encoding_size=8, lstm_size=16, decoder_hidden=(16, 8), time_embedding_size=8)


def state(hip_velocity, lower_velocity):
    B = hip_velocity.shape[0]
    return CharacterState(torch.zeros(B, 3), torch.eye(3).expand(B, 3, 3), torch.zeros(B, 22, 6),
                          torch.zeros(B, 6, 3), hip_velocity, lower_velocity)


# --- loss terms ------------------------------------------------------------------------------


def test_kl_of_a_known_gaussian_per_dimension_with_and_without_free_bits():
    # KL(N(mu, s^2) || N(0, 1)) = 0.5 (mu^2 + s^2 - 1 - ln s^2): mu = 1, s^2 = 1 gives 0.5 nats;
    # mu = 0, s^2 = e gives 0.5 (e - 2) = 0.359 nats.
    mu = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
    logvar = torch.tensor([[0.0, 1.0], [0.0, 1.0]])
    expected = torch.tensor([0.5, 0.5 * (math.e - 2.0)])
    assert torch.allclose(kl_per_dimension(mu, logvar), expected)
    assert kl_loss(mu, logvar, "untrained") == pytest.approx(float(expected.sum()))
    assert kl_loss(mu, logvar, "per_dimension") == pytest.approx(float(expected.mean()))
    # Free bits of 0.4 nats lift the second dimension (0.359) to 0.4, and leave the first alone.
    assert kl_loss(mu, logvar, "per_dimension", free_bits=0.4) == pytest.approx((0.5 + 0.4) / 2)


def test_free_bits_stop_the_gradient_of_a_dimension_below_them():
    mu = torch.tensor([[0.1, 2.0]], requires_grad=True)
    kl_loss(mu, torch.zeros(1, 2), "per_dimension", free_bits=0.25).backward()
    # dimension 0 carries 0.005 nats, under the free bits: no gradient; dimension 1 (2 nats): mu / L.
    assert mu.grad[0, 0] == 0.0 and mu.grad[0, 1] == pytest.approx(2.0 / 2)


def test_foot_loss_is_the_mean_ground_speed_of_the_feet_in_contact():
    # Hip moving 3 cm/frame along x; feet (lower positions 1, 2, 4, 5) moving back by -3, 0, -3, +1.
    lower = torch.zeros(1, 6, 3)
    lower[0, [1, 2, 4, 5], 0] = torch.tensor([-3.0, 0.0, -3.0, 1.0])
    pred = state(torch.tensor([[3.0, 0.0, 0.0]]), lower)
    contacts = torch.tensor([[1.0, 1.0, 0.0, 1.0]])   # ground speeds 0, 3, (0), 4 -> mean over contacts 7/3
    assert float(foot_loss(pred, contacts)) == pytest.approx(7.0 / 3.0)
    # A data-parallel rank divides by the whole batch's count over the ranks instead.
    assert float(foot_loss(pred, contacts, torch.tensor(3.5))) == pytest.approx(7.0 / 3.5)


def test_stack_states_puts_frames_first():
    a, b = state(torch.zeros(2, 3), torch.zeros(2, 6, 3)), state(torch.ones(2, 3), torch.ones(2, 6, 3))
    stacked = stack_states([a, b])
    assert stacked.hip_velocity.shape == (4, 3)
    assert torch.equal(stacked.hip_velocity[:2], a.hip_velocity) and torch.equal(stacked.hip_velocity[2:], b.hip_velocity)


# --- weights and schedules -------------------------------------------------------------------


def manifold_trainer(data, tmp_path, **overrides):
    base = dict(kind="manifold", run_dir=str(tmp_path / "m"), batch_size=4, stage1_iterations=100,
                stage2_iterations=50, ss_epochs=1.0, warmup_epochs=1.0, lr=1e-3, lr_final=1e-4, progress=False,
                model=TOY_MANIFOLD, device="cpu", precision="float32")
    return Trainer(TrainConfig(**{**base, **overrides}), data)


@pytest.fixture(scope="module")
def manifold_file(data, tmp_path_factory):
    base = tmp_path_factory.mktemp("recipe")
    trainer = manifold_trainer(data, base, stage1_iterations=2, stage2_iterations=0)
    trainer.run()
    return str(base / "m" / "checkpoint.pt")


def sampler_trainer(data, tmp_path, manifold_file, **overrides):
    base = dict(kind="sampler", run_dir=str(tmp_path / "s"), batch_size=4, iterations=100, lr=1e-3, lr_final=1e-3,
                manifold_checkpoint=manifold_file, progress=False, model=TOY_SAMPLER, device="cpu",
                precision="float32")
    return Trainer(TrainConfig(**{**base, **overrides}), data)


def test_sampler_weights_in_si_units_are_the_papers_over_centimetres_per_metre(data, tmp_path, manifold_file):
    trainer = sampler_trainer(data, tmp_path, manifold_file)
    trainer.loss_scales = {"rot": 7.0, "leg": 7.0, "pos": 7.0, "bone": 7.0, "foot": 7.0}  # unused in SI units
    w = trainer.effective_weights()
    assert w == {"rot": 1.0, "leg": 1.0 / CENTIMETRES_PER_METRE, "pos": 0.5 / CENTIMETRES_PER_METRE,
                 "bone": 0.5 / CENTIMETRES_PER_METRE, "foot": 0.5 / CENTIMETRES_PER_METRE}
    terms = {"rot": torch.tensor(0.2), "leg": torch.tensor(10.0), "pos": torch.tensor(20.0),
             "bone": torch.tensor(2.0), "foot": torch.tensor(4.0)}
    # 0.2 + 0.1 m + 0.5 (0.2 + 0.02 + 0.04) m
    assert float(trainer.total_loss(terms)) == pytest.approx(0.2 + 0.1 + 0.5 * 0.26)
    centimetres = sampler_trainer(data, tmp_path, manifold_file, loss_units="cm")
    centimetres.loss_scales = dict(trainer.loss_scales)
    assert centimetres.effective_weights() == {"rot": 1.0, "leg": 1.0, "pos": 0.5, "bone": 0.5, "foot": 0.5}
    # 0.2 + 10 cm + 0.5 (20 + 2 + 4) cm
    assert float(centimetres.total_loss(terms)) == pytest.approx(0.2 + 10.0 + 0.5 * 26.0)
    untrained = sampler_trainer(data, tmp_path, manifold_file, loss_units="untrained")
    untrained.loss_scales = {"rot": 0.5, "leg": 2.0, "pos": 4.0, "bone": 1.0, "foot": 8.0}
    assert untrained.effective_weights() == {"rot": 2.0, "leg": 0.5, "pos": 0.125, "bone": 0.5, "foot": 0.0625}
    # Issue 35's second fix: only L_foot's weight changes (5.0 for the paper's 0.5), 4 cm of skate
    # then adding 5.0 x 0.04 m to the total where the paper's weight adds 0.02.
    heavier = sampler_trainer(data, tmp_path, manifold_file, sampler_foot_weight=5.0)
    assert heavier.effective_weights() == {**w, "foot": 5.0 / CENTIMETRES_PER_METRE}
    assert float(heavier.total_loss(terms)) == pytest.approx(0.2 + 0.1 + 0.5 * 0.22 + 5.0 * 0.04)
    # RTN (no foot loss) stays at zero whatever the weight.
    rtn = sampler_trainer(data, tmp_path, manifold_file, sampler_foot_loss=False, sampler_foot_weight=5.0)
    assert rtn.effective_weights()["foot"] == 0.0


def test_manifold_kl_weight_per_dimension_is_not_divided_by_its_untrained_value(data, tmp_path):
    trainer = manifold_trainer(data, tmp_path, kl_weight=0.5)
    trainer.loss_scales = {"rec": 4.0, "kl": 0.01, "foot": 2.0, "bone": 0.5}
    assert trainer.effective_weights() == {"rec": 0.25, "kl": 0.5, "foot": 0.5, "bone": 2.0}
    ramped = manifold_trainer(data, tmp_path, kl_weight=0.5, kl_warmup_epochs=2.0)
    ramped.loss_scales = trainer.loss_scales
    per_epoch = ramped.iterations_per_epoch
    assert ramped.effective_weights()["kl"] == 0.0                      # step 0
    ramped.step = round(per_epoch)                                       # one epoch of two
    assert ramped.effective_weights()["kl"] == pytest.approx(0.5 * round(per_epoch) / per_epoch / 2)
    ramped.step = 10 * round(per_epoch) + 1
    assert ramped.effective_weights()["kl"] == 0.5 and ramped.effective_weights()["rec"] == 0.25
    paper = manifold_trainer(data, tmp_path, kl_weight=0.5, kl_normalisation="untrained")
    paper.loss_scales = trainer.loss_scales
    assert paper.effective_weights()["kl"] == pytest.approx(50.0)


def test_learning_rate_schedules_and_the_batch_size_rule(data, tmp_path, manifold_file):
    m = manifold_trainer(data, tmp_path)   # 1e-3 -> 1e-4 over 100 stage-1 steps, warm-up of 1 epoch
    assert m.learning_rate(0) == pytest.approx(1e-3)
    assert m.learning_rate(50) == pytest.approx(1e-3 - 0.5 * 9e-4)
    per_epoch = m.iterations_per_epoch
    warm = math.ceil(per_epoch)
    assert m.learning_rate(100) == pytest.approx(1e-3 / per_epoch)       # first stage-2 step: (k + 1) / warm-up
    assert m.learning_rate(100 + warm) == pytest.approx(max(1e-4, 1e-3 - 9e-6 * (warm - per_epoch)))
    low = manifold_trainer(data, tmp_path, stage2_lr=2e-4)   # stage 2 warms up to 2e-4 instead
    assert low.learning_rate(99) == pytest.approx(m.learning_rate(99))
    assert low.learning_rate(100) == pytest.approx(2e-4 / per_epoch)
    assert low.learning_rate(100 + warm) == pytest.approx(max(1e-4, 2e-4 - 9e-6 * (warm - per_epoch)))
    s = sampler_trainer(data, tmp_path, manifold_file, batch_size=16, lr_batch_rule="sqrt", lr_reference_batch=4)
    assert s.lr_factor == pytest.approx(2.0) and s.learning_rate(37) == pytest.approx(2e-3)
    linear = sampler_trainer(data, tmp_path, manifold_file, batch_size=16, lr_batch_rule="linear", lr_reference_batch=4)
    assert linear.learning_rate(0) == pytest.approx(4e-3)


def test_scheduled_sampling_is_zero_for_k_epochs_then_rises_to_one_over_k_more(data, tmp_path):
    m = manifold_trainer(data, tmp_path, ss_epochs=2.0)
    per_epoch = m.iterations_per_epoch
    assert m.sampling_probability(0) == 0.0
    assert m.sampling_probability(int(2 * per_epoch)) == pytest.approx(0.0, abs=1 / per_epoch)
    assert m.sampling_probability(int(3 * per_epoch)) == pytest.approx(0.5, abs=1 / per_epoch)
    assert m.sampling_probability(int(4 * per_epoch) + 1) == 1.0


@pytest.mark.parametrize("foot_term", ["positions", "rotations"])
def test_fused_sampler_step_computes_the_per_frame_losses(data, tmp_path, manifold_file, foot_term):
    fused = sampler_trainer(data, tmp_path, manifold_file, fused_step=True, sampler_foot_term=foot_term)
    loop = sampler_trainer(data, tmp_path, manifold_file, fused_step=False, sampler_foot_term=foot_term)
    for trainer in (fused, loop):
        trainer.generator.manual_seed(5)
    batch_f, n_f = fused.sample_batch(fused.generator)
    batch_l, n_l = loop.sample_batch(loop.generator)
    assert n_f == n_l
    terms_f = fused.raw_losses(batch_f, n_f, 1, 1.0, torch.Generator().manual_seed(1))
    terms_l = loop.raw_losses(batch_l, n_l, 1, 1.0, torch.Generator().manual_seed(1))
    for k in terms_l:
        assert float(terms_f[k].detach()) == pytest.approx(float(terms_l[k].detach()), rel=1e-5), k


def test_compiled_sampler_step_gives_the_eager_losses_and_gradients(data, tmp_path, manifold_file):
    eager = sampler_trainer(data, tmp_path, manifold_file)
    compiled = sampler_trainer(data, tmp_path, manifold_file, compile_step=True)
    compiled.model.load_state_dict(eager.model.state_dict())
    for trainer in (eager, compiled):
        trainer.generator.manual_seed(5)
    terms = {}
    for name, trainer in (("eager", eager), ("compiled", compiled)):
        batch, n = trainer.sample_batch(trainer.generator)
        result = trainer.raw_losses(batch, n, 1, 1.0, torch.Generator().manual_seed(1))
        sum(result.values()).backward()
        terms[name] = {k: float(v.detach()) for k, v in result.items()}
    for k in terms["eager"]:
        assert terms["compiled"][k] == pytest.approx(terms["eager"][k], rel=1e-4), k
    grad_eager = eager.model.lstm.weight_hh.grad
    grad_compiled = compiled.model.lstm.weight_hh.grad
    assert torch.allclose(grad_compiled, grad_eager, rtol=1e-3, atol=1e-6 * float(grad_eager.abs().max()))


def test_runs_of_different_batches_are_compared_under_one_set_of_effective_weights():
    import pandas as pd

    from motion_transition.training.speed import comparable_total

    log = pd.DataFrame({"rot": [1.0, 2.0], "pos": [10.0, 20.0], "step": [1, 2]})
    # rot x 1 + pos (cm) x 0.5 / 100: 1 + 0.05 and 2 + 0.1, the step column ignored
    total = comparable_total(log, {"rot": 1.0, "pos": 0.5 / CENTIMETRES_PER_METRE, "foot": 3.0})
    assert total.tolist() == pytest.approx([1.05, 2.1])


def test_the_foot_term_on_rotations_is_the_drawn_feet_s_speed_where_the_truth_is_planted(data, tmp_path, manifold_file):
    """By hand: the FK feet of each generated frame against the frame before (the last context
    frame first), their speed weighted by the ground truth's contacts, over the contacts."""
    from motion_transition.models.model import state_positions

    trainer = sampler_trainer(data, tmp_path, manifold_file, sampler_foot_term="rotations")
    trainer.generator.manual_seed(5)
    batch, n = trainer.sample_batch(trainer.generator)
    C, sk = trainer.model.cfg.context_frames, trainer.skeleton
    with torch.no_grad():
        states = trainer.model.rollout(batch, n, C + n, noise=None, include_target=True,
                                       decode_context=not trainer.config.fused_step)
        feet = torch.stack([state_positions(s, sk)[:, sk.feet] for s in states], 1)   # (B, S, 4, 3)
        before = torch.cat((batch.positions[:, C - 1, sk.feet][:, None], feet[:, :-1]), 1)
        contacts = batch.contacts[:, C:C + len(states)]
        per_frame = (torch.linalg.norm(feet - before, dim=-1) * contacts).sum(dim=(0, 2)) / \
            contacts.sum(dim=(0, 2)).clamp_min(1.0)
        trainer.model.cfg.target_noise = False   # the same rollout inside the loss, without noise
        terms = trainer.raw_losses(batch, n, 1, 1.0, torch.Generator().manual_seed(1))
    assert float(terms["foot"]) == pytest.approx(float(per_frame.mean()), rel=1e-5)
