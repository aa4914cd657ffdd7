"""The planted-feet sweep's figures by content group (issue 35): where they are read from (02's
summary, or the file a variant scored again from its weights left beside it), the ratios to the
ground truth against the issue's targets (hand-computed), and the re-scoring itself, which must
give a variant's committed figures over all windows or write nothing."""

import json

import numpy as np
import pytest

from motion_transition.evaluation import benchmark, metrics
from motion_transition.study import planted_feet, runner as study, sweep_results
from motion_transition.study.sweep_rescore import RescoreProblem, rescore_sweep, rescore_variant
from motion_transition.study.sweeps import BY_CONTENT_FILE, DONE_MARKER


@pytest.fixture
def sandbox(tmp_path, monkeypatch):
    monkeypatch.setattr(study, "REPO_ROOT", tmp_path)
    return tmp_path


def _part(skate, truth, arrival, n_windows):
    lengths = ("5", "15")
    return {"model": {"foot_skate": dict(zip(lengths, skate)), "arrival_cm": dict(zip(lengths, arrival))},
            "ground_truth": {"foot_skate": dict(zip(lengths, truth))}, "n_windows": n_windows}


def _summary(seed, by_content=None):
    bench = {"model": {"L2P": {"5": 1.0 + seed, "15": 2.0}}, "ground_truth": {"foot_skate": {"5": 0.1, "15": 0.1}},
             "n_windows": 9}
    summary = {"dataset": "synthetic", "seed": seed, "benchmark": bench}
    if by_content is not None:
        summary["benchmark_by_content"] = by_content
    return summary


def _write(root, name, summary, sidecar=None):
    data = root / "reports/synthetic/ablations/planted_feet" / f"{name}_data"
    data.mkdir(parents=True)
    (data / "summary.json").write_text(json.dumps(summary))
    if sidecar is not None:
        (data / BY_CONTENT_FILE).write_text(json.dumps({"benchmark_by_content": sidecar}))
    return data


def test_figures_by_content_are_read_from_the_summary_or_the_file_scored_again(sandbox):
    standing = _part((0.05, 0.04), (0.01, 0.01), (1.0, 2.0), 6)
    walking = _part((0.6, 0.9), (0.5, 0.5), (3.0, 4.0), 3)
    turning = _part((0.6, 0.7), (0.5, 0.5), (2.0, 3.0), 2)
    _write(sandbox, "paper-s3", _summary(3, {"hand motions": standing, "walk": walking, "turns": turning}))
    _write(sandbox, "foot=rotations-s0", _summary(0), sidecar={"hand motions": _part((0.02, 0.04), (0.01, 0.01),
                                                                                    (0.5, 1.0), 6)})
    _write(sandbox, "paper-s0", _summary(0))  # trained before 02 scored by content, its weights gone
    table = sweep_results.collect_sweep("planted_feet", "synthetic")
    rows = table[table["section"] == "by_content"]
    assert set(rows["variant"]) == {"paper-s3", "foot=rotations-s0"}
    one = rows[(rows["variant"] == "paper-s3") & (rows["condition"] == "walk") & (rows["metric"] == "foot_skate")
               & (rows["method"] == "model") & (rows["length"] == 15)]
    assert one["value"].tolist() == [0.9]
    fixed = rows[(rows["variant"] == "foot=rotations-s0") & (rows["metric"] == "arrival_cm")]
    assert dict(zip(fixed["length"], fixed["value"])) == {5: 0.5, 15: 1.0}

    ratios = planted_feet.skate_against_targets(table)
    # 0.05 / 0.01 = 5 and 0.04 / 0.01 = 4 against the standing target 3: missed, worst 5 / 3.
    paper = ratios.loc[("paper", "hand motions")]
    assert paper["× ground truth at 5"] == pytest.approx(5.0) and paper["× ground truth at 15"] == pytest.approx(4.0)
    assert paper["target (×)"] == 3.0 and paper["meets it"] == "no" and paper["worst over target"] == pytest.approx(5 / 3)
    # 0.6 / 0.5 = 1.2, 0.9 / 0.5 = 1.8 against locomotion's 1.5: missed by 1.8 / 1.5.
    walk = ratios.loc[("paper", "walk")]
    assert walk["target (×)"] == 1.5 and walk["meets it"] == "no" and walk["worst over target"] == pytest.approx(1.2)
    # 1.2x and 1.4x: within locomotion's 1.5x at every length.
    turns = ratios.loc[("paper", "turns")]
    assert turns["meets it"] == "yes" and turns["worst over target"] == pytest.approx(1.4 / 1.5)
    # 2x and 4x the ground truth: within 3x at 5 frames, not at 15.
    fix = ratios.loc[("foot=rotations", "hand motions")]
    assert fix["× ground truth at 5"] == pytest.approx(2.0) and fix["meets it"] == "no" and fix["runs"] == 1
    skate = planted_feet.by_content(table, "foot_skate")
    assert skate.loc[("ground truth", "walk"), 15] == 0.5 and skate.loc[("paper", "walk"), "runs"] == 1


def _finished_variant(root, data_folder, sweep="planted_feet", name="paper-s3", committed=None):
    """A finished variant's marker and summary, its run folder holding an inference.pt."""
    run_dir = f"build/runs/synthetic/ablations/{sweep}/{name}"
    (root / run_dir).mkdir(parents=True)
    (root / run_dir / "inference.pt").write_bytes(b"weights")
    data = root / f"reports/synthetic/ablations/{sweep}/{name}_data"
    data.mkdir(parents=True)
    marker = {"sweep": sweep, "variant": name, "trained_in": run_dir,
              "parameters": {"dataset": "synthetic", "data_path": str(data_folder), "run_dir": run_dir,
                             "cache_dir": str(root / "cache")}}
    (data / DONE_MARKER).write_text(json.dumps(marker))
    (data / "summary.json").write_text(json.dumps({"seed": 3, "benchmark": committed}))
    return data


def _shifted(local_quats, root_positions, context, n):
    q, p = metrics.interpolation(local_quats, root_positions, context, n)
    return q, p + np.array([2.0, 0.0, 1.0])


def test_a_variant_is_scored_again_only_when_its_weights_give_its_committed_figures(sandbox, monkeypatch, tmp_path):
    from motion_transition.data.datasets import load_motion_data, select_split
    from motion_transition.data.synthetic import generate_synthetic

    folder = tmp_path / "set"
    generate_synthetic(folder, clips_per_subject=1, frames_per_clip=200)
    bench = benchmark.load_benchmark(select_split(load_motion_data("synthetic", folder, cache_dir=tmp_path / "c"),
                                                  "standard"))
    methods = {"interp": benchmark.BASELINES["interp"], "model": _shifted}
    committed = benchmark.evaluate(bench, methods, (5, 15))
    # The "weights" stand for the shifted method: what benchmark_method would build from them.
    monkeypatch.setattr(benchmark, "benchmark_method", lambda weights, threads=None: _shifted)

    data = _finished_variant(sandbox, folder, committed=committed)
    record = rescore_variant("planted_feet", "paper-s3", "synthetic")
    expected = benchmark.evaluate(bench, methods, (5, 15), by_content=True)["by_content"]
    assert record["benchmark_by_content"] == expected
    assert json.loads((data / BY_CONTENT_FILE).read_text())["benchmark_by_content"] == expected
    assert rescore_sweep("planted_feet", "synthetic", log=lambda line: None) == {"paper-s3": "already scored"}

    # Other weights (the committed figures say another model): refused, nothing written.
    wrong = json.loads(json.dumps(committed))
    wrong["model"]["L2P"]["15"] *= 1.01
    other = _finished_variant(sandbox, folder, name="paper-s4", committed=wrong)
    with pytest.raises(RescoreProblem, match="differs from the committed one"):
        rescore_variant("planted_feet", "paper-s4", "synthetic")
    assert not (other / BY_CONTENT_FILE).exists()

    # Weights gone: said, nothing written.
    gone = _finished_variant(sandbox, folder, name="paper-s5", committed=committed)
    (sandbox / "build/runs/synthetic/ablations/planted_feet/paper-s5/inference.pt").unlink()
    outcome = rescore_sweep("planted_feet", "synthetic", names=["paper-s5"], log=lambda line: None)
    assert "are gone" in outcome["paper-s5"] and not (gone / BY_CONTENT_FILE).exists()
