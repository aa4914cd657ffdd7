"""Tests of :mod:`motion_transition.inference.realtime`: the compact graph computes the eager model's
frame (every output of one step within float32 rounding of ``sampler.step``; a whole 100-frame
transition within 5e-3 cm of the eager generator) for every configuration branch it folds;
its float32 ONNX export runs in onnxruntime to the same tolerance; the int8 export quantizes
exactly the large products (all of them, or all but the feature products by default) and
stays close to float32; exports are atomic and bad arguments
are refused.

The trained toy model is the one of ``test_fast_inference`` (2 + 1 manifold steps, 2 sampler
steps on the synthetic set); the other branches use untrained toy models.
"""

import numpy as np
import pytest
import torch

from test_fast_inference import TINY_MANIFOLD, TINY_SAMPLER, centred_request, largest_position_difference, train_sampler

from motion_transition.inference.stepper import STEP_INPUTS, STEP_OUTPUTS, example_inputs
from motion_transition.inference.fast import FastGenerator
from motion_transition.inference.export import OnnxStepper
from motion_transition.models.model import CharacterState, ManifoldConfig, MotionManifold, SamplerConfig, TransitionSampler, state_positions
from motion_transition.inference.realtime import FEATURE_PRODUCTS, CompactStepper, export_compact_onnx, quantized_products
from motion_transition.inference.transition import TransitionGenerator

N_FRAMES = 100
# Over 100 free-running frames the recurrence grows float32 rounding (a reordered sum here, another
# GEMM library in onnxruntime) to about 1e-3 cm on characters 400 cm from the origin, where one
# unit in the last place is 3e-5 cm; 5e-3 cm is 0.05 mm.
TRANSITION_TOLERANCE_CM = 5e-3
TOY_MIN_WEIGHTS = 100


@pytest.fixture(scope="module")
def sampler(data, tmp_path_factory):
    return train_sampler(data, tmp_path_factory.mktemp("run_compact"), "outputs")


@pytest.fixture(scope="module")
def request_frames(data, sampler):
    return centred_request(data, sampler.cfg.context_frames, N_FRAMES)


def eager_step(model, x):
    """sampler.step + state_positions on the step inputs ``x`` (FastStepper's layout)."""
    state = CharacterState(*x[:6])
    target = CharacterState(x[6], state.hip_rotation, state.rot6.clone(), x[7], x[4], x[5])
    target.rot6[:, torch.as_tensor(model.skeleton.upper)] = x[8].reshape(x[0].shape[0], -1, 6)
    with torch.no_grad():
        nxt, (h, c), _ = model.step(state, target, x[9], (x[10], x[11]))
    return [getattr(nxt, f) for f in ("hip_position", "hip_rotation", "rot6", "lower_positions", "hip_velocity",
                                      "lower_velocity")] + [h, c, state_positions(nxt, model.skeleton)]


def assert_step_matches(model, atol=1e-4):
    compact = CompactStepper(model).eval()
    x = example_inputs(compact, batch=3, seed=1)
    x = x[:9] + (torch.tensor([3.0, 17.0, 45.0]),) + x[10:]      # inside, at and beyond the clamp
    x = x[:10] + (torch.randn(3, model.cfg.lstm_size) * 0.5, torch.randn(3, model.cfg.lstm_size) * 0.5)
    ref = eager_step(model, x)
    with torch.inference_mode():
        out = compact(*x)
    assert len(out) == len(ref)
    for name, a, b in zip(STEP_OUTPUTS, out, ref):
        assert a.shape == b.shape, name
        scale = float(b.abs().max()) + 1.0
        assert float((a - b).abs().max()) < atol * scale, name


def test_one_compact_step_matches_the_eager_step(sampler):
    assert_step_matches(sampler)


@pytest.mark.parametrize("sampler_overrides, manifold_overrides", [
    (dict(time_embedding_size=5), {}),                          # odd size, zeros beyond it
    (dict(time_embedding=False), {}),
    (dict(time_embedding_clamp=0.0), dict(gate_input="condition")),
])
def test_other_configurations_match_the_eager_step(sampler, sampler_overrides, manifold_overrides):
    torch.manual_seed(5)
    sk = sampler.skeleton
    manifold = MotionManifold(sk, ManifoldConfig(**{**TINY_MANIFOLD, **manifold_overrides})).eval()
    model = TransitionSampler(sk, manifold, SamplerConfig(**{**TINY_SAMPLER, **sampler_overrides})).eval()
    assert_step_matches(model)


def test_compact_transition_follows_the_eager_generator(sampler, request_frames):
    context, target = request_frames
    eager = TransitionGenerator(sampler).generate_transition(context, target, N_FRAMES)
    compact = FastGenerator(sampler, backend="compact").generate(context, target, N_FRAMES)
    assert compact["global_positions"].shape == eager["global_positions"].shape
    assert largest_position_difference(compact, eager) < TRANSITION_TOLERANCE_CM
    assert np.abs(compact["local_quats"] - eager["local_quats"]).max() < 1e-4


def test_blending_by_weights_is_refused(sampler):
    sk = sampler.skeleton
    manifold = MotionManifold(sk, ManifoldConfig(**{**TINY_MANIFOLD, "blend": "weights"}))
    with pytest.raises(ValueError, match="blend"):
        CompactStepper(TransitionSampler(sk, manifold, SamplerConfig(**TINY_SAMPLER)))


def test_compact_backends_refuse_seeded_noise(sampler, request_frames):
    with pytest.raises(ValueError, match="noise"):
        FastGenerator(sampler, backend="compact").generate(*request_frames, 5, seed=1)


# --- ONNX -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def exported(sampler, tmp_path_factory):
    pytest.importorskip("onnxruntime", reason="onnxruntime is not installed")
    folder = tmp_path_factory.mktemp("compact_onnx")
    compact = CompactStepper(sampler).eval()
    # the toy model's products are small: quantize every one of at least TOY_MIN_WEIGHTS weights
    paths = {w: export_compact_onnx(compact, folder / f"{w}.onnx", weights=w, min_quantized_weights=TOY_MIN_WEIGHTS)
             for w in ("float32", "int8")}
    paths["int8-all"] = export_compact_onnx(compact, folder / "int8-all.onnx", weights="int8", keep_float=(),
                                            min_quantized_weights=TOY_MIN_WEIGHTS)
    return paths


def test_float32_onnx_transition_follows_the_eager_generator(sampler, request_frames, exported):
    import onnx

    model = onnx.load(exported["float32"])
    assert [i.name for i in model.graph.input] == list(STEP_INPUTS)
    assert [o.name for o in model.graph.output] == list(STEP_OUTPUTS)
    assert all(i.type.tensor_type.shape.dim[0].dim_param for i in model.graph.input)
    context, target = request_frames
    eager = TransitionGenerator(sampler).generate_transition(context, target, N_FRAMES)
    ort = FastGenerator(sampler, backend="compact-onnx", onnx_path=exported["float32"]).generate(context, target, N_FRAMES)
    assert largest_position_difference(ort, eager) < TRANSITION_TOLERANCE_CM


@pytest.mark.parametrize("variant, keep_float", [("int8-all", ()), ("int8", FEATURE_PRODUCTS)])
def test_int8_export_quantizes_the_large_products_only(exported, variant, keep_float):
    import onnx
    from onnx import numpy_helper

    float_model = onnx.load(exported["float32"])
    planned = quantized_products(float_model, TOY_MIN_WEIGHTS, keep_float)
    inits = {i.name: numpy_helper.to_array(i) for i in float_model.graph.initializer}
    products = [n for n in float_model.graph.node if n.op_type == "MatMul" and n.input[1] in inits]
    large = [n for n in products if inits[n.input[1]].ndim in (2, 3) and inits[n.input[1]].size >= TOY_MIN_WEIGHTS
             and not n.input[1].split(".")[-1].startswith(keep_float)]
    assert sorted(planned["per_channel"] + planned["per_tensor"]) == sorted(n.name for n in large)
    assert planned["per_channel"] and planned["per_tensor"], "the toy model should have products of both kinds"
    int8 = onnx.load(exported[variant])
    remaining = {n.name for n in int8.graph.node if n.op_type == "MatMul"}
    assert not remaining & {n.name for n in large}, "a product to quantize stayed float32"
    kept = {n.name for n in products} - {n.name for n in large}
    assert kept <= remaining, "a product kept float32 was quantized"
    if keep_float:
        assert any(n.input[1].split(".")[-1].startswith(keep_float) for n in products if n.name in kept)
    int8_weights = [i for i in int8.graph.initializer
                    if i.data_type == onnx.TensorProto.INT8 and not i.name.endswith("zero_point")]
    assert sum(numpy_helper.to_array(i).size for i in int8_weights) == sum(inits[n.input[1]].size for n in large)


def test_int8_step_stays_close_to_float32(sampler, exported):
    """The int8 step's error is small against the signal: against how far the float32 step's
    outputs move between two different inputs."""
    compact = CompactStepper(sampler)
    x, other = example_inputs(compact, batch=4, seed=2), example_inputs(compact, batch=4, seed=3)
    float32, int8 = OnnxStepper(exported["float32"]), OnnxStepper(exported["int8-all"])
    ref, out, moved = float32(*x), int8(*x), float32(*other)
    for name in ("next_h", "next_c", "next_hip_velocity", "next_rot6", "positions"):
        k = STEP_OUTPUTS.index(name)
        error = float((out[k] - ref[k]).abs().mean())
        signal = float((moved[k] - ref[k]).abs().mean())
        assert 0 < error < 0.25 * signal, name


def test_export_is_atomic_and_checks_its_weights_argument(sampler, tmp_path):
    compact = CompactStepper(sampler)
    with pytest.raises(ValueError, match="weights"):
        export_compact_onnx(compact, tmp_path / "x.onnx", weights="int4")
    target = tmp_path / "step.onnx"
    target.write_bytes(b"old")

    class Broken(CompactStepper):
        def _step(self, *inputs):
            raise RuntimeError("export failed half-way")

    broken = Broken(sampler)
    with pytest.raises(RuntimeError, match="half-way"):
        export_compact_onnx(broken, target)
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["step.onnx"]


def test_bound_loop_repeats_the_onnx_steps_exactly(sampler, exported):
    """Frames on bound buffers (outputs written into the next frame's inputs) equal frames of
    OnnxStepper fed by hand; the state can be read back; a restart starts over."""
    from motion_transition.inference.realtime import BoundLoop

    x = [t.numpy() for t in example_inputs(CompactStepper(sampler), batch=2, seed=4)]
    loop = BoundLoop(exported["int8"], batch=2)
    step = OnnxStepper(exported["int8"])
    for _ in range(2):
        loop.start(x[:6], x[6:9], x[10], x[11])
        state, h, c = list(x[:6]), x[10], x[11]
        for k in range(6):
            dt = 12.0 - k
            positions = loop.step(dt).copy()
            out = step(*state, *x[6:9], np.full(2, dt, np.float32), h, c)
            state, h, c = [o.numpy() for o in out[:6]], out[6].numpy(), out[7].numpy()
            assert np.array_equal(positions, out[8].numpy()), k
        now, h_now, c_now = loop.state()
        assert np.array_equal(h_now, h) and np.array_equal(c_now, c)
        assert all(np.array_equal(a, b) for a, b in zip(now, state))


def test_bound_loop_refuses_a_graph_that_is_not_a_step(tmp_path):
    import onnx
    from onnx import TensorProto, helper

    from motion_transition.inference.realtime import BoundLoop

    graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g",
                              [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])],
                              [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])])
    path = tmp_path / "identity.onnx"
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(path))
    with pytest.raises(ValueError, match="identity.onnx.*not a step graph"):
        BoundLoop(path, batch=1)


def test_start_loop_gives_the_frames_of_generate(sampler, request_frames, exported):
    context, target = request_frames
    gen = FastGenerator(sampler, backend="compact-int8", onnx_path=exported["int8"])
    whole = gen.generate(context, target, 12)["global_positions"]
    loop = gen.start_loop(context, target, 12)
    frames = np.stack([loop.step(12 + 1 - k).copy() for k in range(12)], axis=1)
    assert np.array_equal(frames, whole)
    with pytest.raises(ValueError, match="ONNX backend"):
        FastGenerator(sampler, backend="compact").start_loop(context, target, 12)


@pytest.mark.parametrize("backend", ["onnx", "compact-onnx"])
def test_a_sampler_without_z_dt_keeps_every_step_input(data, backend):
    """The exporters drop an input the graph does not read; dt must come back, or the bound
    loop and the positional calls feed h where dt belongs (found by the z_dt sweep's none-s0).
    The int8 graph is quantized from the float one after the input is restored."""
    from test_defaults import TINY, _untrained

    from motion_transition.inference.export import onnx_session
    from motion_transition.inference.stepper import STEP_INPUTS
    from motion_transition.models.model import SamplerConfig

    torch.manual_seed(3)
    model = _untrained(SamplerConfig(**TINY, time_embedding=False)).eval()
    gen = FastGenerator(model, backend=backend)
    assert [i.name for i in onnx_session(gen.onnx_path).get_inputs()] == list(STEP_INPUTS)
    context, target = centred_request(data, model.cfg.context_frames, 20)
    frames = gen.generate(context, target, 20)["global_positions"]
    loop = gen.start_loop(context, target, 20)
    looped = np.stack([loop.step(21 - k).copy() for k in range(20)], axis=1)
    np.testing.assert_allclose(looped, frames, atol=1e-4)
    if backend == "onnx":
        eager = TransitionGenerator(model).generate_transition(context, target, 20)["global_positions"]
        assert np.abs(frames - eager).max() < 1e-3
