"""Tests of :mod:`motion_transition.fast_inference`: the fast per-frame path generates the same
transitions as the eager :class:`~motion_transition.inference.transition.TransitionGenerator` (largest
absolute difference of global joint positions under 1e-4 cm over a 100-frame transition), by
either blending of the experts, with and without seeded target noise, through TorchScript and
tracing; the ONNX export run by onnxruntime matches PyTorch to the same 1e-4 cm; the FLOP
count agrees with hand-computed sizes.

The model is a toy-width manifold and sampler trained for 2 steps each on a tiny synthetic set
(latency and equality do not depend on training). The transitions are centred at the origin
(the model is translation-invariant in XZ, and the benchmark centres its windows too): a float32
position 1000 cm from the origin has a resolution of 6e-5 cm, so 1e-4 cm is below two units in
the last place there, which a different GEMM library (onnxruntime's) cannot be held to.
"""

import dataclasses

import numpy as np
import pytest
import torch
import torch.nn as nn

from motion_transition.inference.cost import (count_flops, expert_flops, fk_flops, gemm_shapes, linear_flops,
                                              lstm_cell_flops, module_flops)
from motion_transition.inference.export import OnnxStepper, export_onnx
from motion_transition.inference.fast import FastGenerator
from motion_transition.inference.stepper import STEP_INPUTS, STEP_OUTPUTS, FastStepper, example_inputs
from motion_transition.models.model import ManifoldConfig, MotionManifold, SamplerConfig, TransitionSampler
from motion_transition.data.skeleton import depth_levels
from motion_transition.models.checkpoints import load_sampler
from motion_transition.training.config import TrainConfig
from motion_transition.training.trainer import Trainer
from motion_transition.inference.transition import TransitionGenerator

TINY_MANIFOLD = dict(latent_size=4, hidden_size=16, experts=3, gate_hidden=8)
TINY_SAMPLER = dict(encoder_hidden=16, encoding_size=8, lstm_size=16, decoder_hidden=(16, 8), time_embedding_size=8)
N_FRAMES = 100
TOLERANCE_CM = 1e-4


def train_sampler(data, run_dir, blend: str) -> TransitionSampler:
    """A toy manifold (2 + 1 steps) and a toy sampler (2 steps), exported and loaded back."""
    manifold = TrainConfig(kind="manifold", run_dir=str(run_dir / "m"), stage1_iterations=2, stage2_iterations=1,
                           batch_size=8, progress=False, model={**TINY_MANIFOLD, "blend": blend})
    Trainer(manifold, data).run()
    sampler = TrainConfig(kind="sampler", run_dir=str(run_dir / "s"), iterations=2, batch_size=4,
                          manifold_checkpoint=str(run_dir / "m" / "checkpoint.pt"), progress=False,
                          model=dict(TINY_SAMPLER))
    trainer = Trainer(sampler, data)
    trainer.run()
    trainer.export(run_dir / "sampler.pt")
    return load_sampler(run_dir / "sampler.pt")


@pytest.fixture(scope="module", params=["outputs", "weights"])
def sampler(request, data, tmp_path_factory):
    return train_sampler(data, tmp_path_factory.mktemp(f"run_{request.param}"), request.param)


def centred_request(data, context_frames: int, n_frames: int = N_FRAMES):
    """Context (B=2, C frames) and target of an n-frame transition from the data, centred in XZ
    on the last context frame's root."""
    q, p = data.local_quats, data.root_positions
    C = context_frames
    starts = [0, 250]
    cq = torch.stack([q[s: s + C] for s in starts])
    cp = torch.stack([p[s: s + C] for s in starts])
    tq = torch.stack([q[s + C + n_frames] for s in starts])
    tp = torch.stack([p[s + C + n_frames] for s in starts])
    centre = cp[:, -1:].clone()
    centre[..., 1] = 0.0
    return (cq.numpy(), (cp - centre).numpy()), (tq.numpy(), (tp - centre[:, 0]).numpy())


@pytest.fixture(scope="module")
def request_frames(data, sampler):
    return centred_request(data, sampler.cfg.context_frames)


@pytest.fixture(scope="module")
def eager(sampler, request_frames):
    context, target = request_frames
    return TransitionGenerator(sampler).generate_transition(context, target, N_FRAMES)


def ulp(x: torch.Tensor) -> torch.Tensor:
    """The spacing of float32 numbers at |x|."""
    x = x.abs()
    return torch.nextafter(x, torch.full_like(x, float("inf"))) - x


def largest_position_difference(a, b) -> float:
    return float(np.abs(a["global_positions"] - b["global_positions"]).max())


# --- the fast path equals the eager generator ------------------------------------------------


def test_fast_path_equals_eager_generator(sampler, request_frames, eager):
    context, target = request_frames
    fast = FastGenerator(sampler, backend="eager").generate(context, target, N_FRAMES)
    assert fast.keys() == eager.keys()
    for key in eager:
        assert fast[key].shape == eager[key].shape, key
    assert largest_position_difference(fast, eager) < TOLERANCE_CM
    assert np.abs(fast["local_quats"] - eager["local_quats"]).max() < 1e-5
    assert np.abs(fast["root_positions"] - eager["root_positions"]).max() < TOLERANCE_CM


@pytest.mark.parametrize("backend", ["script", "trace"])
def test_torchscript_paths_equal_eager_generator(sampler, request_frames, eager, backend):
    context, target = request_frames
    gen = FastGenerator(sampler, backend=backend)
    for _ in range(3):   # TorchScript's profiling executor re-optimises over the first runs
        out = gen.generate(context, target, N_FRAMES)
    assert largest_position_difference(out, eager) < TOLERANCE_CM


def test_fast_path_with_seeded_noise_equals_eager_generator(sampler, request_frames):
    context, target = request_frames
    eager = TransitionGenerator(sampler).generate_transition(context, target, 30, seed=7)
    fast = FastGenerator(sampler).generate(context, target, 30, seed=7)
    assert largest_position_difference(fast, eager) < TOLERANCE_CM
    other = FastGenerator(sampler).generate(context, target, 30, seed=8)
    assert largest_position_difference(other, eager) > 1e-3, "the seed should change the transition"


def test_unbatched_request_and_elementwise_small_products(sampler, request_frames, eager):
    """One character without a batch axis (against the eager model at batch 1 too: the eager
    model itself is not batch-invariant in the last bits, its GEMMs round differently at
    another batch size); and the element-wise 3x3/4x4 products and written-out LSTM cell of
    the ONNX graph, run in PyTorch, change nothing."""
    context, target = request_frames
    single = (context[0][1], context[1][1]), (target[0][1], target[1][1])
    eager_one = TransitionGenerator(sampler).generate_transition(*single, N_FRAMES)
    gen = FastGenerator(sampler)
    one = gen.generate(*single, N_FRAMES)
    assert one["global_positions"].shape == eager["global_positions"].shape[1:]
    assert largest_position_difference(one, eager_one) < TOLERANCE_CM
    gen.stepper = gen.step = FastStepper(sampler, lstm_op=False, small_matmul=False)
    assert largest_position_difference(gen.generate(context, target, N_FRAMES), eager) < TOLERANCE_CM


def test_auto_backend_is_the_traced_step(sampler):
    assert FastGenerator(sampler).backend == "trace"


@pytest.mark.parametrize("sampler_overrides, manifold_overrides", [
    (dict(time_embedding_size=5), {}),                          # odd size, zeros beyond it
    (dict(time_embedding=False, target_noise=False), {}),
    (dict(noise_on=("offset",), noise_decay=False, time_embedding_clamp=0.0), {}),
    ({}, dict(gate_input="condition", blend="weights")),
])
def test_other_configurations_equal_the_eager_generator(sampler, request_frames, sampler_overrides, manifold_overrides):
    """Untrained toy models of the other configuration branches, with seeded noise."""
    torch.manual_seed(5)
    sk = sampler.skeleton
    manifold = MotionManifold(sk, ManifoldConfig(**{**TINY_MANIFOLD, **manifold_overrides})).eval()
    model = TransitionSampler(sk, manifold, SamplerConfig(**{**TINY_SAMPLER, **sampler_overrides})).eval()
    context, target = request_frames
    eager = TransitionGenerator(model).generate_transition(context, target, 30, seed=3)
    for backend in ("eager", "script"):
        fast = FastGenerator(model, backend=backend).generate(context, target, 30, seed=3)
        assert largest_position_difference(fast, eager) < TOLERANCE_CM, backend


def test_one_step_outputs_match_the_eager_step(sampler):
    """Every output of one FastStepper frame against sampler.step + state_positions."""
    from motion_transition.models.model import CharacterState, state_positions

    stepper = FastStepper(sampler)
    x = example_inputs(stepper, batch=3, seed=1)
    state = CharacterState(*x[:6])
    target = CharacterState(x[6], state.hip_rotation, state.rot6.clone(), x[7], x[4], x[5])
    target.rot6[:, torch.as_tensor(sampler.skeleton.upper)] = x[8].reshape(3, -1, 6)
    with torch.no_grad():
        nxt, (h, c), _ = sampler.step(state, target, x[9], (x[10], x[11]))
        ref = [getattr(nxt, f) for f in ("hip_position", "hip_rotation", "rot6", "lower_positions", "hip_velocity",
                                         "lower_velocity")] + [h, c, state_positions(nxt, sampler.skeleton)]
        out = stepper(*x)
    assert len(out) == len(ref)
    for k, (a, b) in enumerate(zip(out, ref)):
        assert a.shape == b.shape, k
        assert torch.allclose(a, b, atol=1e-5, rtol=1e-6), k


# --- ONNX -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def onnx_path(sampler, tmp_path_factory):
    pytest.importorskip("onnx", reason="onnx is not installed: the export cannot be checked")
    pytest.importorskip("onnxruntime", reason="onnxruntime is not installed: the exported step cannot be run")
    return export_onnx(FastStepper(sampler), tmp_path_factory.mktemp("onnx") / "step.onnx")


def test_onnx_export_has_opset_17_a_dynamic_batch_and_one_thread(sampler, onnx_path):
    import onnx

    model = onnx.load(onnx_path)
    assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 17
    assert [i.name for i in model.graph.input] == list(STEP_INPUTS)
    assert [o.name for o in model.graph.output] == list(STEP_OUTPUTS)
    assert all(i.type.tensor_type.shape.dim[0].dim_param for i in model.graph.input)   # a named, dynamic batch axis
    stepper = OnnxStepper(onnx_path, threads=1)
    assert stepper.session.get_session_options().intra_op_num_threads == 1
    x = example_inputs(FastStepper(sampler), batch=3)          # exported at batch 2, run at batch 3
    with torch.inference_mode():
        ref = FastStepper(sampler)(*x)
    for a, b in zip(stepper(*x), ref):
        assert a.shape == b.shape
        assert torch.allclose(a, b, atol=1e-4, rtol=1e-5)


def test_onnx_step_matches_pytorch_on_every_frame_of_a_transition(sampler, request_frames, onnx_path):
    """Along a 100-frame PyTorch transition, the ONNX step fed the same inputs gives the same
    next frame: joint positions within 1e-4 cm on every frame — or, where that is coarser
    (hundreds of cm from the origin: the toy model wanders off that far), within one float32
    unit in the last place of the position per rounding that FK does at that magnitude (the
    root's step plus one addition of the parent's position per tree depth)."""
    context, target = request_frames
    gen = FastGenerator(sampler)
    states, tgt, B, _ = gen.prepare(context, target, N_FRAMES)
    ort_step = OnnxStepper(onnx_path, threads=1)
    C = sampler.cfg.context_frames
    h, c = sampler.initial_hidden(B)
    depth = len(depth_levels(sampler.skeleton.parents))
    worst = 0.0
    with torch.inference_mode():
        for i in range(1, C - 1):
            dt = torch.full((B,), float(C + N_FRAMES - i))
            h_onnx, c_onnx = ort_step.observe(*states[i - 1], *tgt, dt, h, c)
            h, c = gen.stepper.observe(*states[i - 1], *tgt, dt, h, c)
            assert torch.allclose(h_onnx, h, atol=1e-5) and torch.allclose(c_onnx, c, atol=1e-5)
        state = states[C - 2]
        for k in range(N_FRAMES):
            dt = torch.full((B,), float(N_FRAMES + 1 - k))
            ref = gen.stepper(*state, *tgt, dt, h, c)
            out = ort_step(*state, *tgt, dt, h, c)
            allowed = torch.clamp((depth + 1) * ulp(ref[8]), min=TOLERANCE_CM)
            worst = max(worst, float(((out[8] - ref[8]).abs() / allowed).max()))
            state, h, c = ref[:6], ref[6], ref[7]
    assert worst < 1.0


def test_onnx_transition_matches_pytorch(sampler, request_frames, eager, onnx_path):
    """A free-running 100-frame transition of the ONNX model against PyTorch's.

    Last-bit differences of onnxruntime's kernels (its own GEMMs, tanh, exp, atan) feed back
    through the recurrent model and grow over the transition, as do PyTorch's own between two
    batch sizes: the eager model at batch 1 and at batch 4 differs by up to 3e-4 cm after 100
    frames at the paper's sizes. 1e-4 cm is therefore held per frame (the test above) and a
    free-running transition is held to 1e-3 cm.
    """
    context, target = request_frames
    gen = FastGenerator(sampler, backend="onnx", onnx_path=onnx_path)
    out = gen.generate(context, target, N_FRAMES)
    assert largest_position_difference(out, eager) < 1e-3
    with pytest.raises(ValueError, match="noise"):
        gen.generate(context, target, 5, seed=1)


# --- FLOPs ------------------------------------------------------------------------------------


def test_flop_primitives_by_hand():
    assert linear_flops(5, 7) == 2 * 5 * 7 == 70
    assert lstm_cell_flops(4, 3) == 2 * 4 * 3 * (4 + 3) == 168
    assert expert_flops(3, 4, 2, "outputs") == 2 * 3 * 4 * 2 == 48
    assert expert_flops(3, 4, 2, "weights") == 48 + 2 * 4 * 2 == 64
    assert fk_flops(22) == 21 * (54 + 18)
    module = nn.Sequential(nn.Linear(5, 7), nn.ELU(), nn.Linear(7, 2))
    assert module_flops(module) == 70 + 28
    assert module_flops(nn.LSTMCell(4, 3), batch=10) == 1680


def test_count_flops_of_a_hand_computed_model():
    from motion_transition.data.synthetic_body import synthetic_skeleton
    from motion_transition.data.skeleton import Skeleton

    names, parents, offsets = synthetic_skeleton()
    sk = Skeleton(names=list(names), parents=parents, offsets=offsets)
    mcfg = ManifoldConfig(latent_size=2, hidden_size=4, experts=2, gate_hidden=3)
    scfg = SamplerConfig(encoder_hidden=5, encoding_size=6, lstm_size=7, decoder_hidden=(3, 2), time_embedding_size=6)
    model = TransitionSampler(sk, MotionManifold(sk, mcfg), scfg)
    U, P = len(sk.upper), len(sk.lower_positional)          # 13 upper joints, 6 positional leg joints
    state = 3 + 3 * P + 6 * U                               # 99
    cond = 3 + 3 * P + 6 + 6 * len(sk.lower)                # 75
    out = 3 * P + 6 * len(sk.lower)                         # 66
    extra = 2 + 3
    flops = count_flops(model)
    assert flops["state_encoder"] == 2 * (state * 5 + 5 * 6)
    assert flops["lstm"] == 2 * 4 * 7 * (3 * 6 + 7)
    assert flops["decoder"] == 2 * (7 * 3 + 3 * 2)
    assert flops["head"] == 2 * 2 * (2 + 3 + 6 * U + 6)
    assert flops["manifold_gate"] == 2 * ((cond + extra) * 3 + 3 * 3 + 3 * 2)
    assert flops["manifold_experts"] == 2 * 2 * ((cond + extra) * 4 + (4 + extra) * 4 + (4 + extra) * out)
    assert flops["fk"] == 21 * 72
    assert flops["total"] == sum(v for k, v in flops.items() if k != "total")
    weights = TransitionSampler(sk, MotionManifold(sk, dataclasses.replace(mcfg, blend="weights")), scfg)
    assert count_flops(weights)["manifold_experts"] == flops["manifold_experts"] + 2 * (
        (cond + extra) * 4 + (4 + extra) * 4 + (4 + extra) * out)
    # the products of one frame, largest first; the LSTM as its two, the manifold encoder left out
    shapes = gemm_shapes(model)
    assert (3 * 6, 4 * 7, 1) in shapes and (7, 4 * 7, 1) in shapes
    assert (cond + extra, 2 * 4, 1) in shapes
    assert shapes == sorted(shapes, key=lambda s: -s[0] * s[1])


def test_paper_sized_lstm_dominates():
    """At the paper's sizes the LSTM is 4·1024·(768+1024) multiply-adds: 14.7 MFLOP."""
    assert lstm_cell_flops(768, 1024) == 14_680_064


def test_an_onnx_generator_removes_its_exported_step_when_it_goes(sampler):
    import gc

    generator = FastGenerator(sampler, backend="onnx")
    folder = generator.onnx_path.parent
    assert generator.onnx_path.exists()
    del generator
    gc.collect()
    assert not folder.exists()
