"""Each default is typed once: a notebook's parameters cell, the sweep variants and the
steppers agree with the dataclass configs (models/model.py, training/config.py), and the check
itself fails on a disagreement."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from motion_transition.models.model import ManifoldConfig, SamplerConfig
from motion_transition.study import sweeps
from motion_transition.study.notebooks import config_disagreements, parameter_defaults
from motion_transition.study.profiles import BUDGET_KNOBS
from motion_transition.study.runner import REPO_ROOT
from motion_transition.training.config import TrainConfig

NOTEBOOKS = REPO_ROOT / "notebooks"
TRAINING_NOTEBOOKS = {"01_manifold": (TrainConfig, ManifoldConfig), "02_sampler": (TrainConfig, SamplerConfig)}


@pytest.mark.parametrize("name", sorted(TRAINING_NOTEBOOKS))
def test_a_notebook_types_no_recipe_default_of_its_own(name):
    defaults = parameter_defaults(NOTEBOOKS / f"{name}.py")
    configs = TRAINING_NOTEBOOKS[name]
    named = {f.name for c in configs for f in dataclasses.fields(c)} & set(defaults)
    assert len(named - BUDGET_KNOBS) >= 10, "the check must see the notebook's recipe knobs"
    assert config_disagreements(defaults, configs, exempt=BUDGET_KNOBS) == []


def test_the_check_names_a_disagreement():
    defaults = {"time_embedding_clamp": 45.0, "noise_on": ["target", "offset"], "lstm_size": 1024, "iterations": 7}
    assert config_disagreements(defaults, (SamplerConfig, TrainConfig), exempt=BUDGET_KNOBS) == [
        "time_embedding_clamp = 45.0, but SamplerConfig.time_embedding_clamp = 30.0"]
    assert config_disagreements(defaults, (TrainConfig,)) == ["iterations = 7, but TrainConfig.iterations = 2000"]


def test_budget_knobs_are_training_fields():
    assert BUDGET_KNOBS <= {f.name for f in dataclasses.fields(TrainConfig)}


@pytest.mark.parametrize("sweep", sorted(sweeps.SWEEPS))
def test_every_variant_knob_not_varied_is_the_config_default(sweep):
    """A variant writes every knob of its group; the ones it does not vary are SamplerConfig's."""
    fields = {f.name: f.default for f in dataclasses.fields(SamplerConfig)}
    paper = next(v for v in sweeps.SWEEPS[sweep] if v.name == "paper-s0")
    for name, value in paper.parameters.items():
        if name in fields:
            assert value == fields[name], f"{sweep}/paper-s0 sets {name} = {value!r}, SamplerConfig says {fields[name]!r}"


# --------------------------------------------------------------------------- steppers


@dataclasses.dataclass
class _ConfigWithANewKnob(SamplerConfig):
    """A sampler config as it would be with a knob added and no stepper taught it."""

    noise_per_step: bool = False


def _untrained(sampler_config):
    from motion_transition.data.skeleton import Skeleton
    from motion_transition.data.synthetic import synthetic_skeleton
    from motion_transition.models.model import MotionManifold, TransitionSampler

    names, parents, offsets = synthetic_skeleton()
    skeleton = Skeleton(names, parents, offsets)
    manifold = MotionManifold(skeleton, ManifoldConfig(latent_size=4, hidden_size=16, experts=3, gate_hidden=8))
    return TransitionSampler(skeleton, manifold, sampler_config)


TINY = dict(encoder_hidden=16, encoding_size=8, lstm_size=16, decoder_hidden=(16, 8), time_embedding_size=8)


@pytest.mark.parametrize("stepper", ["FastStepper", "CompactStepper"])
def test_a_stepper_refuses_a_config_field_it_does_not_implement(stepper):
    from motion_transition.inference.realtime import CompactStepper
    from motion_transition.inference.stepper import FastStepper

    cls = {"FastStepper": FastStepper, "CompactStepper": CompactStepper}[stepper]
    cls(_untrained(SamplerConfig(**TINY)))  # every field of today's config is implemented
    with pytest.raises(ValueError, match=f"{stepper} does not implement _ConfigWithANewKnob field\\(s\\) noise_per_step"):
        cls(_untrained(_ConfigWithANewKnob(**TINY)))


def test_the_steppers_take_z_dt_and_the_noise_mask_from_the_model_module():
    """The table the steppers gather from is the eager embedding, element for element."""
    from motion_transition.models.model import noise_mask, time_embedding_table, time_to_arrival_embedding

    cfg = SamplerConfig(encoding_size=12, time_embedding_size=8, time_embedding_clamp=30.0)
    table = time_embedding_table(cfg)
    dt = torch.tensor([1.0, 7.0, 29.0, 45.0])
    angle = dt.clamp(max=table.clamp)[:, None] / table.denominator
    row = torch.cat((torch.sin(angle), torch.cos(angle[:, :table.n_cos]), torch.zeros_like(angle[:, :1])), -1)
    expected = time_to_arrival_embedding(dt, 8, 12, 30.0)
    assert torch.equal(row.index_select(1, table.gather), expected)
    assert table.padded and expected[:, 8:].abs().max() == 0
    assert noise_mask(SamplerConfig(noise_on=("offset",))).tolist() == [0.0, 0.0, 1.0]
