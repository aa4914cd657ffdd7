"""Tests of :func:`motion_transition.evaluation.experiments.compare_paths` against hand-built truths: a
method identical to the reference drifts 0 cm and scores the same; one whose root is moved by
a known vector drifts by exactly that vector's length in every window."""

import numpy as np
import pytest

from motion_transition.evaluation import metrics
from motion_transition.evaluation.benchmark import evaluate, load_benchmark
from motion_transition.evaluation.experiments import compare_paths


@pytest.fixture(scope="module")
def bench(data):
    prepared = load_benchmark(data, split="train")
    assert prepared.num_windows > 0
    return prepared


def shifted(method, shift):
    def moved(local_quats, root_positions, n_context, n_transition):
        q, p = method(local_quats, root_positions, n_context, n_transition)
        return q, p + np.asarray(shift)

    return moved


def test_compare_paths_scores_like_evaluate_and_measures_the_drift(bench):
    methods = {"model": metrics.interpolation, "same": metrics.interpolation,
               "shifted": shifted(metrics.interpolation, [3.0, 0.0, 4.0])}
    results, divergence = compare_paths(bench, methods, "model", lengths=(5, 15))
    reference = evaluate(bench, {"model": metrics.interpolation}, lengths=(5, 15))
    assert results["model"] == reference["model"]
    assert results["same"] == reference["model"]
    assert results["ground_truth"] == reference["ground_truth"]
    assert list(divergence.index) == ["same", "shifted"]
    assert (divergence.loc["same"] == 0).all()
    np.testing.assert_allclose(divergence.loc["shifted"].to_numpy(), 5.0, rtol=1e-9)
    assert set(divergence.columns) == {(k, n) for k in ("mean cm", "max cm") for n in (5, 15)}


def test_arrival_counts_the_frame_from_which_the_hip_stays_at_the_target():
    from motion_transition.evaluation.experiments import arrival, travelling

    target = np.zeros((3, 3))
    n = 10
    x = np.zeros((3, n, 3))
    x[0, :, 0] = np.linspace(100.0, 0.0, n)        # reaches 0 at the last frame: on time
    x[1, :, 0] = np.r_[np.linspace(100.0, 0.0, 6), np.zeros(4)]   # there at frame 5: 4 frames early
    x[2, :, 0] = np.linspace(100.0, 40.0, n)       # 40 cm short, 6.67 cm/frame at the end
    x[1, 2, 0] = 5.0                               # passing through the radius early does not count
    miss, late = arrival(x, target, radius_cm=10.0)
    # frame 8 of row 0 is at 11.1 cm, frame 9 at 0: arrives at the last frame
    assert late[0] == 0 and late[1] == -4
    assert late[2] == pytest.approx(1 + (40.0 - 10.0) / (60.0 / 9))
    assert miss.tolist() == pytest.approx([0.0, 0.0, 40.0])
    start = np.array([[100.0, 0, 0], [25.0, 0, 0], [0, 50.0, 5.0]])
    assert travelling(start, target, radius_cm=10.0).tolist() == [True, False, False]  # only XZ counts


def test_an_evaluation_gives_the_same_figures_under_any_ambient_thread_count(data, tmp_path):
    """benchmark_method(threads=...) pins the count for its calls and restores the caller's."""
    import torch
    from test_fast_inference import train_sampler

    from motion_transition.evaluation.benchmark import benchmark_method
    from motion_transition.evaluation.experiments import changed_duration

    train_sampler(data, tmp_path, "outputs")
    bench = load_benchmark(data, split="train")
    method = benchmark_method(tmp_path / "sampler.pt", threads=1)
    before = torch.get_num_threads()
    tables = []
    for ambient in (1, 2):
        torch.set_num_threads(ambient)
        tables.append(changed_duration(bench, {"model": method}, durations=(8, 45), slow_factor=10, slow_windows=2))
        assert torch.get_num_threads() == ambient
    torch.set_num_threads(before)
    columns = ["foot_skate", "last_frame_to_target_cm", "frames_late"]
    assert tables[0][columns].equals(tables[1][columns])


def test_noise_loudness_follows_the_schedule(data, tmp_path):
    import dataclasses

    from test_fast_inference import train_sampler

    from motion_transition.evaluation.experiments import noise_loudness

    sampler = train_sampler(data, tmp_path, "outputs")
    bench = load_benchmark(data, split="train")
    cfg = sampler.cfg
    table = noise_loudness(sampler, bench, dts=(0, 5, 10, 30, 60), draws=64).set_index("dt")
    e = cfg.encoding_size
    # λ = 0 up to t_zero (5), 0.2 at 10, 1 from t_period (30); a draw's norm is about std·√e
    assert table.loc[0, "noise_norm_target"] == 0 and table.loc[5, "noise_norm_offset"] == 0
    assert table.loc[30, "noise_norm_target"] == pytest.approx(cfg.target_noise_std * np.sqrt(e), rel=0.1)
    assert table.loc[10, "noise_norm_target"] == pytest.approx(0.2 * table.loc[30, "noise_norm_target"], rel=1e-5)
    assert table.loc[60, "noise_norm_offset"] == pytest.approx(table.loc[30, "noise_norm_offset"], rel=1e-6)
    assert (table["noise_to_target"] == table["noise_norm_target"] / table["target_norm"]).all()
    sampler.cfg = dataclasses.replace(cfg, noise_on=("target",))
    quiet_offset = noise_loudness(sampler, bench, dts=(30,)).iloc[0]
    assert quiet_offset["noise_norm_offset"] == 0 and quiet_offset["noise_norm_target"] > 0


def test_the_figures_by_content_are_each_groups_own_and_weigh_up_to_the_whole(bench):
    """Each group's figures equal an evaluation of that group's windows alone, and L2P (a mean
    over windows and frames) over all windows is the window-weighted mean of the groups'."""
    import numpy as np

    from motion_transition.evaluation.benchmark import content_group

    shifted_root = shifted(metrics.interpolation, [1.0, 0.0, 2.0])
    methods = {"interp": metrics.interpolation, "model": shifted_root}
    results = evaluate(bench, methods, lengths=(5, 15), by_content=True)
    groups = np.asarray([content_group(c) for c in bench.contents])
    assert sorted(results["by_content"]) == sorted(set(groups)) and len(set(groups)) >= 2
    for group, part in results["by_content"].items():
        alone = evaluate(bench.subset(groups == group), methods, lengths=(5, 15))
        assert part["n_windows"] == int((groups == group).sum())
        for method in ("interp", "model", "ground_truth"):
            for metric, values in alone[method].items():
                np.testing.assert_allclose([part[method][metric][n] for n in values], list(values.values()),
                                           rtol=1e-9, err_msg=f"{group} {method} {metric}")
    for n in ("5", "15"):
        weighted = sum(part["n_windows"] * part["model"]["L2P"][n] for part in results["by_content"].values())
        np.testing.assert_allclose(weighted / results["n_windows"], results["model"]["L2P"][n], rtol=1e-9)
