"""Tests of :func:`motion_transition.evaluation.compare_paths` against hand-built truths: a
method identical to the reference drifts 0 cm and scores the same; one whose root is moved by
a known vector drifts by exactly that vector's length in every window."""

import numpy as np
import pytest

from motion_transition import metrics
from motion_transition.benchmark import evaluate, load_benchmark
from motion_transition.evaluation import compare_paths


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
