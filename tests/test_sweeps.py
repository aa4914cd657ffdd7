"""Tests of the ablation sweeps (motion_transition.sweeps), without a kernel.

The execution function is replaced by a fake one with the signature of
``study.run_notebook`` that writes what 02_sampler writes (summary.json, losses.csv) and
counts its calls, so that reuse, rerun and resume decisions are checked in milliseconds.
"""

import ast
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from motion_transition.study import reports, runner as study, sweep_cli, sweep_effects, sweep_plots, sweep_results, sweeps
from motion_transition.util import atomic

SAMPLER_PY = study.REPO_ROOT / "notebooks" / "02_sampler.py"


def _parameters_cell_names(path):
    """The names assigned in the cell after ``# %% tags=["parameters"]``, parsed independently."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("# %%") and "parameters" in line)
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("# %%")), len(lines))
    tree = ast.parse("\n".join(lines[start + 1 : end]))
    return {t.id for node in tree.body if isinstance(node, ast.Assign) for t in node.targets if isinstance(t, ast.Name)}


SAMPLER_PARAMETERS = _parameters_cell_names(SAMPLER_PY)


# --------------------------------------------------------------------------- variant lists


def test_the_parameters_cell_parses_and_agrees_with_notebook_defaults():
    assert {"target_noise", "t_zero", "time_embedding_size", "seed", "iterations", "run_dir"} <= SAMPLER_PARAMETERS
    assert set(sweeps.sampler_defaults(SAMPLER_PY.parent)) == SAMPLER_PARAMETERS


@pytest.mark.parametrize("name", sorted(sweeps.SWEEPS))
def test_variant_lists_are_well_formed(name):
    variants = sweeps.SWEEPS[name]
    names = [v.name for v in variants]
    assert len(names) == len(set(names)), "variant names must be unique"
    for variant in variants:
        assert isinstance(variant, sweeps.Variant) and variant.description
        assert set(variant.parameters) <= SAMPLER_PARAMETERS, variant.name
        assert not {"run_dir", "output_dir", "dataset"} & set(variant.parameters)  # the sweep sets those
        json.dumps(variant.parameters)  # papermill must be able to inject them
        seed = sweeps.SEED_SUFFIX.search(variant.name)
        if seed:
            assert variant.parameters.get("seed") == int(seed.group(1)), variant.name
    # The paper's configuration with two seeds at least, as the seed-spread reference; three in
    # the ablations, and three of the headline ablation ("none") too.
    seeds = {g: [v.name for v in variants if v.group == g] for g in ("paper", "none")}
    assert seeds["paper"][:2] == ["paper-s0", "paper-s1"]
    if name in ("z_target", "z_dt"):
        assert seeds["paper"] == ["paper-s0", "paper-s1", "paper-s2"]
        assert seeds["none"] == ["none-s0", "none-s1", "none-s2"]
    # A variant may carry its seed group's bare name (the size sweep's `lstm=256` beside
    # `lstm=256-s1`) only as that group's seed 0 with the same configuration otherwise, so that
    # the bare name never hides another setting.
    by_name = {v.name: v for v in variants}
    for group in {v.group for v in variants if v.group != v.name} & set(by_name):
        bare = by_name[group]
        assert bare.parameters.get("seed", 0) == 0, group
        for member in (v for v in variants if v.group == group and v.name != group):
            assert {k: x for k, x in member.parameters.items() if k != "seed"} == bare.parameters, member.name


def test_z_target_variants_cover_the_brief():
    by = {v.name: v.parameters for v in sweeps.Z_TARGET_VARIANTS}
    assert by["paper-s0"]["t_zero"] == 5 and by["paper-s0"]["t_period"] == 30 and by["paper-s0"]["noise_decay"]
    assert by["none-s0"]["target_noise"] is False and by["none-s1"]["seed"] == 1
    assert by["constant"]["noise_decay"] is False and by["paper-s2"] == {**by["paper-s0"], "seed": 2}
    assert {by["t_zero=0"]["t_zero"], by["t_zero=10"]["t_zero"]} == {0, 10}
    assert {by["t_period=15"]["t_period"], by["t_period=60"]["t_period"]} == {15, 60}
    assert {by["std=0.25"]["target_noise_std"], by["std=1.0"]["target_noise_std"]} == {0.25, 1.0}


def test_z_dt_variants_cover_the_brief():
    by = {v.name: v.parameters for v in sweeps.Z_DT_VARIANTS}
    assert by["none-s0"]["time_embedding"] is False and by["none-s2"]["seed"] == 2
    assert by["paper-s1"] == {**by["paper-s0"], "seed": 1}
    assert by["paper-s0"]["time_embedding_size"] == 256 and by["paper-s0"]["time_embedding_clamp"] == 30
    assert {by["d=64"]["time_embedding_size"], by["d=128"]["time_embedding_size"]} == {64, 128}
    assert {by[f"clamp={c}"]["time_embedding_clamp"] for c in (0, 15, 45)} == {0, 15, 45}
    assert len({v.group for v in sweeps.Z_DT_VARIANTS}) == 7  # the paper, none, two sizes, three clamps


def test_a_scaled_sweep_keeps_each_variants_question():
    at_512 = {v.name: v for v in sweeps.profile_variants("z_dt", "full")}
    paper = at_512["paper-s0"].parameters
    assert (paper["lstm_size"], paper["encoder_hidden"], paper["encoding_size"]) == (512, 256, 128)
    assert paper["time_embedding_size"] == 128  # the whole encoding, as the paper's 256 of 256
    # d=64 of the paper's 256 dims is a quarter: 32 of 128, and so named; d=128 (a half) is d=64.
    assert "d=128" not in at_512 and at_512["d=32"].parameters["time_embedding_size"] == 32
    assert at_512["d=64"].parameters["time_embedding_size"] == 64 and "half" in at_512["d=64"].description
    assert at_512["clamp=15"].parameters["time_embedding_clamp"] == 15 and at_512["clamp=15"].parameters["lstm_size"] == 512
    # The paper-size checks: unscaled, seeded, named by the size.
    check = at_512["none@1024-s0"]
    assert check.group == "none@1024" and check.parameters == {**dict(sweeps.Z_DT_VARIANTS[3].parameters)}
    assert "lstm_size" not in check.parameters and check.parameters["seed"] == 0
    z_target = {v.name: v for v in sweeps.profile_variants("z_target", "full")}
    assert z_target["paper-s1"].parameters["encoding_size"] == 128 and "paper@1024-s0" in z_target
    # The size sweep is not scaled, and its LSTM 512 is the scaled sweeps' paper-s0 (so it is copied, not retrained).
    sizes = {v.name: v for v in sweeps.profile_variants("lstm_size", "full")}
    assert sizes["paper-s0"].parameters.get("lstm_size", 1024) == 1024
    defaults = sweeps.sampler_defaults(SAMPLER_PY.parent)
    assert (sweeps._effective(sizes["lstm=512"].parameters, defaults)
            == sweeps._effective(z_target["paper-s0"].parameters, defaults)
            == sweeps._effective(at_512["paper-s0"].parameters, defaults))
    # Its further LSTM-512 seeds are the scaled sweeps' paper-s1 and paper-s2, and each size's seeds
    # differ from its seed 0 in the seed alone (one group, so the frontier has a spread).
    for seed in (1, 2):
        assert (sweeps._effective(sizes[f"lstm=512-s{seed}"].parameters, defaults)
                == sweeps._effective(z_target[f"paper-s{seed}"].parameters, defaults))
        for size in (512, 256):
            seeded = sizes[f"lstm={size}-s{seed}"]
            assert seeded.group == f"lstm={size}" and seeded.parameters == {**sizes[f"lstm={size}"].parameters, "seed": seed}
    assert sweeps._effective(z_target["paper@1024-s0"].parameters, defaults) == sweeps._effective(sizes["paper-s0"].parameters, defaults)
    assert sweeps.at_scale(sweeps.Z_DT_VARIANTS[0], 1024) is sweeps.Z_DT_VARIANTS[0]
    # The held-out-content checks: at the sweep's scale, on that split and its own manifold.
    heldout = z_target["none@heldout-s0"]
    assert heldout.group == "none@heldout" and heldout.parameters["target_noise"] is False
    assert heldout.parameters["split"] == "heldout-content" and heldout.parameters["lstm_size"] == 512
    assert heldout.parameters["manifold_checkpoint"] == "checkpoints/{dataset}/heldout-content/manifold.pt"
    assert {k: v for k, v in heldout.parameters.items() if k not in ("split", "manifold_checkpoint")} \
        == z_target["none-s0"].parameters


def test_profiles_and_selection():
    for profile, spec in sweeps.SWEEP_PROFILES.items():
        assert set(spec["parameters"]) <= SAMPLER_PARAMETERS, profile
        assert spec["parameters"]["n_examples"] == 0, "a variant's report carries no animation (~1.6 MB each)"
        base = sweeps.base_parameters(profile)
        assert "{dataset}" not in json.dumps(base)
        for name in sweeps.SWEEPS:
            sweeps.select_variants(name, profile=profile)  # the default lists name real variants
    assert len(sweeps.select_variants("z_target", profile="tiny")) == 2
    checks = len(sweeps.SWEEP_PROFILES["full"]["paper_size_checks"]["z_dt"])
    assert len(sweeps.select_variants("z_dt", profile="full")) == len(sweeps.Z_DT_VARIANTS) + checks
    assert [v.name for v in sweeps.select_variants("z_dt", ["d=32", "none@1024-s0"], "full")] == ["d=32", "none@1024-s0"]
    with pytest.raises(ValueError, match="under profile full"):
        sweeps.select_variants("z_dt", ["d=64x"], "full")
    assert sweeps.base_parameters("tiny", overrides={"iterations": None, "batch_size": 4})["iterations"] == sweeps.SWEEP_PROFILES["tiny"]["parameters"]["iterations"]
    assert sweeps.base_parameters("tiny", overrides={"batch_size": 4})["batch_size"] == 4
    full = sweeps.base_parameters("full")
    assert full["manifold_checkpoint"] == "checkpoints/bandai-namco-2/manifold.pt"
    with pytest.raises(ValueError):
        sweeps.select_variants("z_dt", ["paper-s0", "nope"])


def test_noise_curves_and_embeddings():
    dts = np.arange(0, 61)
    paper = sweep_results.noise_decay_curve(sweeps.Z_TARGET_VARIANTS[0].parameters, dts)
    assert paper[5] == 0 and paper[30] == 1 and paper[60] == 1 and 0 < paper[17] < 1
    assert not sweep_results.noise_decay_curve({"target_noise": False}, dts).any()
    assert (sweep_results.noise_decay_curve({"target_noise": True, "noise_decay": False}, dts) == 1).all()
    z = sweep_results.time_embedding_map({"time_embedding_size": 64, "time_embedding_clamp": 30.0}, np.arange(91))
    assert z.shape == (91, 256) and not z[:, 64:].any() and np.allclose(z[30], z[90])
    assert not sweep_results.time_embedding_map({"time_embedding": False}, np.arange(5)).any()


# --------------------------------------------------------------------------- the done marker


def _summary(seed, scale=1.0, finished=True):
    """A summary.json of the shape 02_sampler writes."""
    bench = {m: {str(n): scale * (n / 10 + (0.01 * seed if m != "NPSS" else 0)) for n in (5, 15, 30, 45)}
             for m in ("L2Q", "L2P", "NPSS", "foot_skate")}
    return {
        "dataset": "synthetic", "profile": "sweep-tiny", "seed": seed,
        "config": {"target_noise": True, "noise_decay": True, "t_zero": 5.0, "t_period": 30.0,
                   "time_embedding": True, "time_embedding_size": 256, "time_embedding_clamp": 30.0},
        "schedule": {"iterations_done": 20, "training_seconds": 3.5, "epochs": 0.1},
        "run": {"step": 20, "total": 20, "finished": finished},
        "benchmark": {"interp": {k: dict(v) for k, v in bench.items()}, "model": bench,
                      "ground_truth": {"foot_skate": {"5": 0.1}}, "n_windows": 7},
        "far_targets": [{"method": "model", "target": t, "target_distance_cm": 100.0, "foot_skate": 1.0 + seed,
                         "last_frame_to_target_cm": 5.0, "last_step_cm": 1.0} for t in ("1x", "2x", "-1x")],
        "changed_duration": [{"method": "model", "frames": n, "speed": f"{30 / n:g}x", "foot_skate": 0.5,
                              "last_frame_to_target_cm": 2.0 * n, "frames_late": 1.0, "n_windows": 7,
                              "seconds": 0.1} for n in (8, 15, 45, 60, 90)],
    }


class FakeRunner:
    """Stands for study.run_notebook: records the calls and writes the notebook's outputs."""

    def __init__(self, fail=()):
        self.calls = []
        self.fail = set(fail)

    def __call__(self, py_path, parameters, paths, profile="tiny", label=None):
        name = Path(py_path).stem
        self.calls.append((name, dict(parameters)))
        assert Path(py_path).read_text() == SAMPLER_PY.read_text()  # a copy of 02_sampler, named after the variant
        data_dir = paths.dataset_dir(parameters["dataset"]) / f"{name}_data"
        assert data_dir == study.REPO_ROOT / parameters["output_dir"]
        shutil.rmtree(data_dir, ignore_errors=True)  # a published run's data replaces the old
        data_dir.mkdir(parents=True)
        run_dir = study.REPO_ROOT / parameters["run_dir"]
        resumed = (run_dir / "checkpoint.pt").exists()
        (run_dir / "checkpoint.pt").write_text("weights")
        result = study.NotebookResult(name, "ok", 0.5, reports.now_utc(), profile, parameters, data_dir=data_dir)
        if name in self.fail:
            result.status = "failed"
            result.failure = study.CellFailure(3, "trainer.run()", "TrainingError", "boom")
            return result
        summary = _summary(parameters["seed"])
        summary["resumed"] = resumed
        (data_dir / "summary.json").write_text(json.dumps(summary))
        pd.DataFrame({"step": [10, 20], "loss": [2.0, 1.0 + parameters["seed"]]}).to_csv(data_dir / "losses.csv", index=False)
        result.html = paths.dataset_dir(parameters["dataset"]) / f"{name}.html"
        result.ipynb = result.html.with_suffix(".ipynb")
        result.html.write_text("<html></html>")
        result.ipynb.write_text("{}")
        return result


@pytest.fixture
def sandbox(tmp_path, monkeypatch):
    """Reports and build folders in a temporary repository root."""
    monkeypatch.setattr(study, "REPO_ROOT", tmp_path)
    (tmp_path / "notebooks").mkdir()
    (tmp_path / "notebooks" / "02_sampler.py").write_text(SAMPLER_PY.read_text())
    return tmp_path


def _run(runner, variants=("paper-s0", "none-s0"), base=None, **kwargs):
    base = base or sweeps.base_parameters("tiny")
    return sweeps.run_sweep("z_target", list(variants), base, "synthetic", runner=runner, **kwargs)


def test_variants_are_run_with_their_paths_and_parameters(sandbox):
    runner = FakeRunner()
    records = _run(runner)
    assert [r["status"] for r in records] == ["ok", "ok"]
    name, params = runner.calls[1]
    assert name == "none-s0" and params["target_noise"] is False and params["seed"] == 0
    assert params["run_dir"] == "build/runs/synthetic/ablations/z_target/none-s0"
    assert params["output_dir"] == "reports/synthetic/ablations/z_target/none-s0_data"
    sweep = sandbox / "reports/synthetic/ablations/z_target"
    assert (sweep / "none-s0.html").is_file() and (sweep / "none-s0_data" / sweeps.DONE_MARKER).is_file()
    index = json.loads((sweep / "index.json").read_text())
    assert set(index["notebooks"]) == {"paper-s0", "none-s0"}
    assert records[0]["summary"] == "reports/synthetic/ablations/z_target/paper-s0_data/summary.json"


def test_done_variants_are_reused_and_changed_ones_rerun(sandbox):
    runner = FakeRunner()
    _run(runner)
    assert len(runner.calls) == 2
    records = _run(runner)  # same parameters: nothing runs
    assert len(runner.calls) == 2 and [r["status"] for r in records] == ["reused", "reused"]

    changed = {**sweeps.base_parameters("tiny"), "batch_size": 2}  # a training parameter (tiny uses 4)
    records = _run(runner, base=changed)
    assert len(runner.calls) == 4 and [r["status"] for r in records] == ["ok", "ok"]
    summary = json.loads((sandbox / "reports/synthetic/ablations/z_target/paper-s0_data/summary.json").read_text())
    assert summary["resumed"] is False  # a checkpoint of another configuration is not resumed

    more = {**changed, "iterations": 40}  # a longer budget: rerun, resuming the checkpoint
    _run(runner, variants=["paper-s0"], base=more)
    assert len(runner.calls) == 5
    summary = json.loads((sandbox / "reports/synthetic/ablations/z_target/paper-s0_data/summary.json").read_text())
    assert summary["resumed"] is True

    _run(runner, variants=["paper-s0"], base=more, force=True)
    assert len(runner.calls) == 6


def test_a_retrained_manifold_invalidates_done_variants(sandbox):
    manifold = sandbox / "build/runs/synthetic/manifold/checkpoint.pt"
    manifold.parent.mkdir(parents=True)
    manifold.write_bytes(b"manifold one")
    runner = FakeRunner()
    _run(runner, variants=["paper-s0"])
    _run(runner, variants=["paper-s0"])
    assert len(runner.calls) == 1
    manifold.write_bytes(b"manifold two")
    records = _run(runner, variants=["paper-s0"])
    assert len(runner.calls) == 2 and records[0]["status"] == "ok"
    summary = json.loads((sandbox / "reports/synthetic/ablations/z_target/paper-s0_data/summary.json").read_text())
    assert summary["resumed"] is False


def test_unfinished_or_failed_variants_are_not_marked_done(sandbox):
    runner = FakeRunner(fail={"none-s0"})
    records = _run(runner)
    assert [r["status"] for r in records] == ["ok", "failed"]
    assert "TrainingError: boom" in sweeps.failures(records)[0]
    data = sandbox / "reports/synthetic/ablations/z_target/none-s0_data"
    assert not (data / sweeps.DONE_MARKER).exists()
    runner.fail.clear()
    records = _run(runner)
    assert [r["status"] for r in records] == ["reused", "ok"]

    # A run stopped by its wall-clock budget wrote a summary but is resumed next time.
    paper = sandbox / "reports/synthetic/ablations/z_target/paper-s0_data/summary.json"
    summary = json.loads(paper.read_text())
    summary["run"]["finished"] = False
    paper.write_text(json.dumps(summary))
    records = _run(runner)
    assert [r["status"] for r in records] == ["ok", "reused"]


def test_the_same_configuration_in_another_sweep_is_copied_not_retrained(sandbox):
    runner = FakeRunner()
    base = sweeps.base_parameters("tiny")
    _run(runner, variants=["paper-s0"], base=base)
    records = sweeps.run_sweep("z_dt", ["paper-s0", "none-s0"], base, "synthetic", runner=runner)
    assert [r["status"] for r in records] == ["copied", "ok"]
    assert [name for name, _ in runner.calls] == ["paper-s0", "none-s0"]  # z_dt's paper-s0 did not run
    z_dt = sandbox / "reports/synthetic/ablations/z_dt"
    marker = json.loads((z_dt / "paper-s0_data" / sweeps.DONE_MARKER).read_text())
    assert marker["copied_from"] == "reports/synthetic/ablations/z_target/paper-s0_data"
    assert marker["trained_in"] == "build/runs/synthetic/ablations/z_target/paper-s0"  # not z_dt's, never trained
    assert marker["parameters"]["output_dir"] == "reports/synthetic/ablations/z_dt/paper-s0_data"
    assert (z_dt / "paper-s0.html").is_file() and "paper-s0" in json.loads((z_dt / "index.json").read_text())["notebooks"]
    # Next time it is simply reused; another seed is not a twin; --force retrains.
    records = sweeps.run_sweep("z_dt", ["paper-s0", "paper-s1"], base, "synthetic", runner=runner)
    assert [r["status"] for r in records] == ["reused", "ok"]
    records = sweeps.run_sweep("z_dt", ["paper-s0"], base, "synthetic", runner=runner, force=True)
    assert records[0]["status"] == "ok" and len(runner.calls) == 4


def test_a_variants_own_paths_name_the_data_set_too(sandbox):
    runner = FakeRunner()
    check = {v.name: v for v in sweeps.profile_variants("z_target", "full")}["paper@heldout-s0"]
    records = _run(runner, variants=[check])
    assert records[0]["status"] == "ok"
    name, parameters = runner.calls[0]
    assert name == "paper@heldout-s0" and parameters["split"] == "heldout-content"
    assert parameters["manifold_checkpoint"] == "checkpoints/synthetic/heldout-content/manifold.pt"


def test_superseded_reports_are_retired_and_their_run_folders_kept(sandbox):
    runner = FakeRunner()
    _run(runner)
    sweep = sandbox / "reports/synthetic/ablations/z_target"
    run_dir = sandbox / "build/runs/synthetic/ablations/z_target/none-s0"
    assert sweeps.retire_variants("z_target", ["none-s0", "t_zero=10"], "synthetic") == ["none-s0"]
    assert not (sweep / "none-s0.html").exists() and not (sweep / "none-s0_data").exists()
    assert (sweep / "paper-s0.html").is_file() and (run_dir / "checkpoint.pt").is_file()
    assert set(json.loads((sweep / "index.json").read_text())["notebooks"]) == {"paper-s0"}
    assert "none-s0" not in (sweep / "index.html").read_text()
    assert sweep_results.collect_sweep("z_target", "synthetic", "reports")["variant"].unique().tolist() == ["paper-s0"]
    # Retired, it is trained again (resuming its run folder) the next time the sweep runs it.
    records = _run(runner)
    assert [r["status"] for r in records] == ["reused", "ok"] and len(runner.calls) == 3
    # The command line does the same, and trains nothing.
    assert sweep_cli.main(["--sweep", "z_target", "--dataset", "synthetic", "--retire", "paper-s0,none-s0"]) == 0
    assert [page.name for page in sweep.glob("*.html")] == ["index.html"] and len(runner.calls) == 3
    assert json.loads((sweep / "index.json").read_text())["notebooks"] == {}


def test_two_variants_train_at_once_and_keep_the_sweeps_order(sandbox):
    import threading
    import time

    class SlowRunner(FakeRunner):
        """Each call waits until a second one is in flight (or a timeout): proof they overlap."""

        def __init__(self):
            super().__init__()
            self.in_flight, self.most, self.lock = 0, 0, threading.Lock()

        def __call__(self, *args, **kwargs):
            with self.lock:
                self.in_flight += 1
                self.most = max(self.most, self.in_flight)
            deadline = time.monotonic() + 5
            while self.most < 2 and time.monotonic() < deadline:
                time.sleep(0.01)
            try:
                return super().__call__(*args, **kwargs)
            finally:
                with self.lock:
                    self.in_flight -= 1

    runner = SlowRunner()
    base = sweeps.base_parameters("tiny")
    records = _run(runner, variants=("paper-s0", "none-s0", "constant"), base=base, jobs=2)
    assert runner.most == 2
    assert [r["variant"] for r in records] == ["paper-s0", "none-s0", "constant"]
    assert [r["status"] for r in records] == ["ok", "ok", "ok"]
    index = json.loads((sandbox / "reports/synthetic/ablations/z_target/index.json").read_text())
    assert set(index["notebooks"]) == {"paper-s0", "none-s0", "constant"}  # no update lost
    # Runs at once with the default thread count (every core each) are refused.
    with pytest.raises(ValueError, match="threads"):
        _run(FakeRunner(), base={**base, "threads": 0}, jobs=2)
    with pytest.raises(ValueError, match="at least 1"):
        _run(FakeRunner(), base=base, jobs=0)


def test_unknown_parameters_and_variants_are_refused(sandbox):
    with pytest.raises(ValueError, match="declares no parameter"):
        _run(FakeRunner(), base={**sweeps.base_parameters("tiny"), "not_a_knob": 1})
    with pytest.raises(ValueError, match="no variant"):
        _run(FakeRunner(), variants=["paper-s0", "nope"])
    with pytest.raises(ValueError, match="--only"):
        _run(FakeRunner(), only=["d=64"])
    runner = FakeRunner()
    _run(runner, only=["none-s0"])
    assert [name for name, _ in runner.calls] == ["none-s0"]


# --------------------------------------------------------------------------- collecting


def _fabricate(root, variants):
    sweep = root / "reports/synthetic/ablations/z_target"
    for name, seed, scale in variants:
        data = sweep / f"{name}_data"
        data.mkdir(parents=True)
        (data / "summary.json").write_text(json.dumps(_summary(seed, scale)))
        pd.DataFrame({"step": [10, 20], "loss": [2.0, scale]}).to_csv(data / "losses.csv", index=False)


def test_collect_sweep_builds_the_long_table(sandbox):
    _fabricate(sandbox, [("paper-s0", 0, 1.0), ("paper-s1", 1, 1.0), ("none-s0", 0, 2.0), ("constant", 0, 1.001)])
    table = sweep_results.collect_sweep("z_target", "synthetic")
    assert list(table.columns) == sweep_results.TABLE_COLUMNS
    assert set(table["variant"]) == {"paper-s0", "paper-s1", "none-s0", "constant"}
    assert dict(zip(table["variant"], table["group"])) == {"paper-s0": "paper", "paper-s1": "paper",
                                                          "none-s0": "none", "constant": "constant"}
    assert set(table["section"]) == {"benchmark", "far_targets", "changed_duration", "training"}
    one = table[(table["variant"] == "paper-s1") & (table["section"] == "benchmark") & (table["method"] == "model")
                & (table["metric"] == "L2P") & (table["length"] == 30)]
    assert len(one) == 1 and one["value"].iloc[0] == pytest.approx(3.01) and one["seed"].iloc[0] == 1
    # 4 metrics x 4 lengths x 2 methods + the ground truth's foot skate.
    assert (table[(table["variant"] == "none-s0") & (table["section"] == "benchmark")].shape[0]) == 4 * 4 * 2 + 1
    far = table[(table["section"] == "far_targets") & (table["variant"] == "paper-s0")]
    assert set(far["condition"]) == {"1x", "2x", "-1x"} and far["length"].isna().all()
    assert set(far["metric"]) == {"target_distance_cm", "foot_skate", "last_frame_to_target_cm", "last_step_cm"}
    dur = table[(table["section"] == "changed_duration") & (table["metric"] == "last_frame_to_target_cm")
                & (table["variant"] == "paper-s0")]
    assert dict(zip(dur["length"], dur["value"])) == {8: 16.0, 15: 30.0, 45: 90.0, 60: 120.0, 90: 180.0}
    assert "n_windows" not in set(table["metric"])
    final = table[(table["metric"] == "final_loss")].set_index("variant")["value"]
    assert final["none-s0"] == 2.0

    assert set(sweep_results.collect_sweep("z_target", "synthetic", variants=["none-s0"])["variant"]) == {"none-s0"}
    losses = sweep_results.collect_losses("z_target", "synthetic")
    assert set(losses["variant"]) == {"paper-s0", "paper-s1", "none-s0", "constant"} and len(losses) == 8


def test_seed_groups_and_the_comparison_with_the_reference(sandbox):
    _fabricate(sandbox, [("paper-s0", 0, 1.0), ("paper-s1", 1, 1.0), ("none-s0", 0, 2.0), ("constant", 0, 1.001)])
    table = sweep_results.collect_sweep("z_target", "synthetic")
    spread = sweep_effects.seed_spread(table[table["section"] == "benchmark"])
    paper = spread[(spread["group"] == "paper") & (spread["method"] == "model") & (spread["metric"] == "L2P")
                   & (spread["length"] == 30)].iloc[0]
    assert paper["n_seeds"] == 2 and paper["mean"] == pytest.approx(3.005) and paper["range"] == pytest.approx(0.01)

    comparison = sweep_effects.compare_to_reference(table, metrics=["L2P"])
    by = comparison.set_index(["group", "length"])
    assert bool(by.loc[("none", 30), "exceeds"]) is True      # 6.0 vs 3.005 ± 0.01
    assert bool(by.loc[("constant", 30), "exceeds"]) is False  # 3.003 vs 3.005 ± 0.01
    text = sweep_effects.describe_comparison(comparison)
    assert "**none**" in text and "4 of 4 differences exceed" in text
    assert "**constant**" in text and "none of the 4 differences" in text

    # One seed of the reference: nothing is judged.
    single = table[table["variant"] != "paper-s1"]
    comparison = sweep_effects.compare_to_reference(single, metrics=["L2P"])
    assert comparison["exceeds"].isna().all()
    assert "not judged" in sweep_effects.describe_comparison(comparison)


def test_a_loss_curve_of_one_logged_point_is_still_drawn():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    losses = pd.DataFrame({"variant": ["paper-s0", "none-s0"], "group": ["paper", "none"], "step": [10, 10],
                           "loss": [2.0, 1.5]})
    fig, ax = plt.subplots()
    sweep_plots.plot_losses(ax, losses)
    assert len(ax.lines) == 2
    for line in ax.lines:
        # A single point with no marker renders nothing.
        assert line.get_marker() not in (None, "None", "", " ") and len(line.get_xdata()) == 1
    plt.close(fig)


def test_loss_curves_are_binned_by_transition_length_and_smoothed():
    steps = np.arange(10, 130, 10)
    lengths = np.array([5, 30, 15, 5, 30, 15, 5, 30, 15, 5, 30, 15])
    log = pd.DataFrame({"variant": "paper-s0", "group": "paper", "seed": 0, "step": steps, "seconds": steps / 2.0,
                        "loss": lengths * 0.01 + np.where(steps == 70, 5.0, 0.0), "transition": lengths})
    curves = sweep_results.loss_curves(log, window=3)
    assert list(dict.fromkeys(curves["bin"])) == ["5-12 frames", "13-21 frames", "22-30 frames"]
    short = curves[curves["bin"] == "5-12 frames"]
    assert short["step"].tolist() == [10, 40, 70, 100]
    # the outlier at step 70 is gone under the rolling median of three (its neighbours are 0.05)
    assert short["value"].tolist()[1:3] == pytest.approx([0.05, 0.05])
    assert curves[curves["bin"] == "22-30 frames"]["value"].tolist() == pytest.approx([0.30] * 4)
    old = log.drop(columns="transition")
    assert set(sweep_results.loss_curves(old, x="seconds")["bin"]) == {"all"}


def test_the_size_sweep_scales_the_encoders_with_the_lstm():
    by = {v.name: v.parameters for v in sweeps.LSTM_SIZE_VARIANTS}
    assert by["lstm=512"] == {"lstm_size": 512, "encoder_hidden": 256, "encoding_size": 128, "time_embedding_size": 128}
    assert by["lstm=256"] == {"lstm_size": 256, "encoder_hidden": 128, "encoding_size": 64, "time_embedding_size": 64}
    # the paper's setting here is the same run as in the other sweeps (so it is trained once)
    z_target = {v.name: v.parameters for v in sweeps.Z_TARGET_VARIANTS}
    assert {k: v for k, v in by["paper-s0"].items() if k in z_target["paper-s0"]} == z_target["paper-s0"]


def test_the_variants_table_gives_the_sizes_a_paper_size_check_trains_at(sandbox):
    chosen = sweeps.select_variants("z_target", ["paper-s0", "paper@1024-s0"], profile="full")
    setup = sweep_results.SweepNotebook("z_target", "synthetic", "full", chosen, sweeps.base_parameters("full"),
                                        sandbox / "out", sandbox / "reports")
    sizes = setup.variants_table().set_index("variant")[list(sweep_results.SIZE_FIELDS)]
    assert sizes.loc["paper-s0"].tolist() == [512, 256, 128, 128]  # the sweep's scale
    assert sizes.loc["paper@1024-s0"].tolist() == [1024, 512, 256, 256]  # sets none: the paper's
    assert not setup.variants_table()["finished"].any()  # nothing has run in the sandbox
    _run(FakeRunner(), variants=["paper-s0"], base=sweeps.base_parameters("full"))
    assert setup.variants_table().set_index("variant")["finished"].to_dict() == {"paper-s0": True, "paper@1024-s0": False}



def test_the_variants_overview_says_per_group_what_changes_from_the_method(sandbox):
    chosen = sweeps.select_variants("z_target", ["paper-s0", "paper-s1", "std=0.25", "none@heldout-s0"], profile="full")
    chosen += sweeps.select_variants("paper_tables", ["ae-s0"], profile="full")
    (sandbox / "out").mkdir()
    setup = sweep_results.SweepNotebook("z_target", "synthetic", "full", chosen, sweeps.base_parameters("full"),
                                        sandbox / "out", sandbox / "reports")
    overview = setup.variants_overview()
    assert overview.loc["paper"].tolist() == ["—", "512 / 256 / 128 / 128", "0, 1", "0 of 2"]
    assert overview.loc["std=0.25", "changes from the method"] == "target_noise_std = 0.25"
    assert overview.loc["none@heldout", "changes from the method"] == (
        "target_noise = False; trained on the heldout-content split")
    assert overview.loc["ae", "changes from the method"] == "its own manifold, variational = False"
    assert len(pd.read_csv(sandbox / "out" / "variants.csv")) == 5  # each variant, kept as data


def test_a_variants_weights_are_found_through_the_twin_it_was_copied_from(sandbox):
    runner = FakeRunner()
    base = sweeps.base_parameters("tiny")
    _run(runner, variants=["paper-s0"], base=base)
    sweeps.run_sweep("z_dt", ["paper-s0"], base, "synthetic", runner=runner)  # copied from z_target's
    setup = sweep_results.SweepNotebook("z_dt", "synthetic", "tiny", [sweeps.Z_DT_VARIANTS[0]], base,
                                        sandbox / "out", sandbox / "reports")
    assert setup.checkpoint_of("paper-s0") is None  # the fake runner exports no inference weights
    weights = sandbox / "build/runs/synthetic/ablations/z_target/paper-s0/inference.pt"
    weights.write_text("weights")
    assert setup.checkpoint_of("paper-s0") == weights  # z_dt's copy leads to z_target's run folder
    assert setup.checkpoint_of("never-run") is None


def test_a_variant_whose_run_folder_is_gone_is_timed_on_weights_of_its_own_sizes(sandbox, monkeypatch):
    runner = FakeRunner()
    base = sweeps.base_parameters("tiny")
    _run(runner, variants=["paper-s0", "none-s0"], base=base)
    sweeps.run_sweep("lstm_size", ["lstm=256"], base, "synthetic", runner=runner)
    runs = sandbox / "build/runs/synthetic/ablations"
    for run in ("z_target/none-s0", "lstm_size/lstm=256"):  # paper-s0's run folder has no weights left
        (runs / run / "inference.pt").write_text("weights")
    chosen = [v for v in sweeps.Z_TARGET_VARIANTS if v.name in ("paper-s0", "none-s0")]
    z_target = sweep_results.SweepNotebook("z_target", "synthetic", "tiny", chosen, base, sandbox / "out", sandbox / "reports")
    assert z_target.checkpoint_of("paper-s0") is None
    # none-s0 has the paper's sizes (the noise is not in the real-time graph); lstm=256 has not
    assert z_target.stand_in_of("paper-s0") == ("z_target/none-s0", runs / "z_target/none-s0/inference.pt")
    sizes = {v.name: v for v in sweeps.LSTM_SIZE_VARIANTS}
    lstm_size = sweep_results.SweepNotebook("lstm_size", "synthetic", "tiny", [sizes["lstm=256"]], base,
                                            sandbox / "out", sandbox / "reports")
    (runs / "lstm_size/lstm=256/inference.pt").unlink()
    assert lstm_size.stand_in_of("lstm=256") is None  # no other run of LSTM 256 is left

    timed_on = []

    def frame_latency(gen, bench, repeats, read_rate_gbs):  # the k-th turn's frames all take k ms
        from motion_transition.evaluation.latency import time_frames

        timed_on.append(gen)
        clock, k = [0], len(timed_on) - 1

        def frame(i):
            clock[0] += k * 1_000_000

        return time_frames(frame, repeats * 30, 0, backend="compact-int8", clock=lambda: clock[0], cpu_clock=None,
                           read_rate_gbs=read_rate_gbs, cpu_model="Test CPU")

    monkeypatch.setattr(sweep_results, "realtime_generator", lambda checkpoint: checkpoint)
    monkeypatch.setattr(sweep_results, "realtime_frame_latency", frame_latency)
    monkeypatch.setattr(sweep_results, "measure_read_rate", lambda: 10.0)  # measured once, passed to every turn
    table = pd.DataFrame([{"variant": v, "group": sweeps.group_of(v), "seed": 0, "section": "realtime", "method": "model",
                           "metric": "ms_per_frame_median", "length": None, "condition": None, "value": 9.0}
                          for v in ("paper-s0", "none-s0")])
    retimed_table = z_target.retime(table, bench=None, rounds=3, repeats=2)
    rounds = retimed_table[retimed_table["metric"].isin(sweep_results.ROUND_LATENCIES)]
    assert rounds.set_index(["variant", "metric"])["value"].to_dict() == {
        ("paper-s0", "ms_per_frame_best_round"): 0.0, ("paper-s0", "ms_per_frame_worst_round"): 4.0,
        ("none-s0", "ms_per_frame_best_round"): 1.0, ("none-s0", "ms_per_frame_worst_round"): 5.0}
    retimed = retimed_table[retimed_table["metric"] == "ms_per_frame_median"].set_index("variant")
    assert timed_on == [runs / "z_target/none-s0/inference.pt"] * 6  # paper-s0 on none-s0's weights
    # turns p, n | n, p | p, n: paper-s0 gets turns 0, 3, 4 and none-s0 1, 2, 5 (one after the
    # other, not interleaved, the medians would be 1 and 4)
    assert retimed.loc["paper-s0", "value"] == 3.0 and retimed.loc["none-s0", "value"] == 2.0
    # every figure timed here names the CPU it was timed on
    assert set(retimed_table[retimed_table["section"] == "realtime"]["condition"]) == {"Test CPU"}
    # (a busy host, as the test's may be, is said after it)
    assert retimed.loc["none-s0", "timed"].startswith("here, alone, 3 interleaved rounds")
    assert "on the weights of z_target/none-s0" in retimed.loc["paper-s0", "timed"]
    unmatched = lstm_size.retime(table.assign(variant="lstm=256"), bench=None)
    assert (unmatched["value"] == 9.0).all() and (unmatched["timed"] == "in its report").all()


def test_the_frontier_carries_the_spread_of_the_timing_rounds_and_draws_it():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [(v, g, s, "size", "lstm_size", None, size) for v, g, s, size in
            [("lstm=256", "lstm=256", 0, 256), ("paper-s0", "paper", 0, 1024), ("paper-s1", "paper", 1, 1024)]]
    rows += [("lstm=256", "lstm=256", 0, "realtime", "ms_per_frame_median", None, 0.4),
             ("lstm=256", "lstm=256", 0, "realtime", "ms_per_frame_best_round", None, 0.3),
             ("lstm=256", "lstm=256", 0, "realtime", "ms_per_frame_worst_round", None, 0.9),
             ("paper-s0", "paper", 0, "realtime", "ms_per_frame_median", None, 1.2),  # in its report: no rounds
             ("paper-s1", "paper", 1, "realtime", "ms_per_frame_median", None, 1.4),
             ("lstm=256", "lstm=256", 0, "benchmark", "L2P", 30, 1.4),
             ("paper-s0", "paper", 0, "benchmark", "L2P", 30, 1.0), ("paper-s1", "paper", 1, "benchmark", "L2P", 30, 1.2)]
    table = pd.DataFrame([{"variant": v, "group": g, "seed": k, "section": sec, "method": "model", "metric": m,
                           "length": length, "condition": None, "value": x} for v, g, k, sec, m, length, x in rows])
    frontier = sweep_results.size_frontier(table)
    assert list(frontier.index) == ["lstm=256", "paper"]  # smallest first
    assert frontier.loc["paper", "ms_per_frame_median"] == pytest.approx(1.3)
    assert frontier.loc["paper", "L2P@30"] == pytest.approx(1.1) and frontier.loc["paper", "n_seeds"] == 2
    assert frontier.loc["lstm=256", "ms_per_frame_best_round"] == 0.3
    assert np.isnan(frontier.loc["paper", "ms_per_frame_worst_round"])
    assert sweep_results.budget_text(frontier, 1.0) == (
        "Within 1 ms per frame here (the median over all rounds): LSTM 256 (0.400 ms; its rounds 0.300-0.900).")
    assert sweep_results.budget_text(frontier, 1.5).endswith("LSTM 1024 (1.300 ms).")  # no rounds: no range
    assert sweep_results.budget_text(frontier, 0.1).endswith(": none of the sizes.")
    fig, ax = plt.subplots()
    sweep_plots.plot_frontier(ax, frontier, "L2P@30")
    bars = [c for c in ax.containers if isinstance(c, matplotlib.container.ErrorbarContainer)]
    assert len(bars) == 1  # one bar, for the one size that was timed in rounds
    (segment,) = bars[0].lines[2][0].get_segments()
    assert segment[:, 0].tolist() == pytest.approx([0.3, 0.9]) and segment[:, 1].tolist() == pytest.approx([1.4, 1.4])
    plt.close(fig)
    # The seeds' range on the quality axis: paper's two seeds span L2P 1.0 to 1.2 at 1.3 ms.
    seeds = sweep_results.frontier_seeds(table)
    assert seeds.loc["paper", "L2P@30"].tolist() == [1.0, 1.2]
    fig, ax = plt.subplots()
    sweep_plots.plot_frontier(ax, frontier, "L2P@30", seeds=seeds, reference=3.1)
    by_label = {c.get_label(): c for c in ax.containers if isinstance(c, matplotlib.container.ErrorbarContainer)}
    vertical = [s for s in by_label["range over seeds"].lines[2][0].get_segments() if s[0, 0] == pytest.approx(1.3)]
    assert vertical[0][:, 1].tolist() == pytest.approx([1.0, 1.2])
    assert any("off the scale" in t.get_text() for t in ax.texts)  # Interpolation at 3.1 is not drawn as a line
    plt.close(fig)


def test_the_paper_size_check_is_read_against_the_paper_setting_at_its_own_size():
    rows = [("paper-s0", "paper", 0, 1.0), ("paper-s1", "paper", 1, 1.1), ("none-s0", "none", 0, 1.5),
            ("none-s1", "none", 1, 1.6), ("paper@1024-s0", "paper@1024", 0, 0.9), ("none@1024-s0", "none@1024", 0, 0.8)]
    table = pd.DataFrame([{"variant": v, "group": g, "seed": k, "section": "benchmark", "method": "model",
                           "metric": "L2P", "length": 30, "condition": None, "value": x} for v, g, k, x in rows])
    comparison = sweep_effects.compare_to_reference(table, "paper", metrics=["L2P"])
    assert list(comparison["group"]) == ["none"]  # the checks are not compared with the LSTM-512 paper
    assert comparison["difference"].iloc[0] == pytest.approx(0.5) and comparison["exceeds"].iloc[0]
    check = sweep_effects.scale_check(table, "paper", metrics=["L2P"])
    assert len(check) == 1
    row = check.iloc[0]
    assert row["group"] == "none" and row["effect_scaled"] == pytest.approx(0.5)
    assert row["seed_spread_scaled"] == pytest.approx(0.1) and row["effect_at_1024"] == pytest.approx(-0.1)
    assert not row["same_direction"]  # here the paper-size run disagrees, and the table says so
    assert sweep_effects.scale_check(table[~table["group"].str.contains("@")]).empty
    # The held-out-content check is read the same way, against the paper's setting on its split.
    heldout = pd.DataFrame([{**table.iloc[0].to_dict(), "variant": f"{g}@heldout-s0", "group": f"{g}@heldout", "value": x}
                            for g, x in (("paper", 2.0), ("none", 2.3))])
    both = pd.concat([table, heldout], ignore_index=True)
    by_tag = {tag: sweep_effects.scale_check(both, "paper", metrics=["L2P"], tag=tag) for tag in ("1024", "heldout")}
    assert by_tag["1024"]["effect_at_1024"].iloc[0] == pytest.approx(-0.1) and "effect_at_heldout" not in by_tag["1024"]
    row = by_tag["heldout"].iloc[0]
    assert len(by_tag["heldout"]) == 1 and row["effect_at_heldout"] == pytest.approx(0.3) and row["same_direction"]
    text = sweep_effects.describe_scale_check(by_tag["heldout"], "on the held-out content")
    assert "1 of 1 effects point the same way on the held-out content" in text
    assert "L2P@30 +0.5 (spread 0.1), +0.3 on the held-out content." in text  # the effect that counted, checked
    assert "do not" not in text
    # An effect beyond the sweep's spread that turns round under the check is named as one that does not agree.
    turned = both.copy()
    turned.loc[turned["group"] == "none@heldout", "value"] = 1.7
    text = sweep_effects.describe_scale_check(sweep_effects.scale_check(turned, "paper", metrics=["L2P"], tag="heldout"),
                                              "on the held-out content")
    assert "0 of 1 effects point the same way" in text and "of the 1 beyond the seed spread in the sweep, 0 agree. " \
        "1 do not: L2P@30 +0.5 (spread 0.1), -0.3 on the held-out content." in text
    # An effect within the sweep's spread (0.05 < 0.1) that is beyond it under the check (0.4) is named apart.
    quiet = both.assign(value=np.where(both["group"] == "none", both["value"] - 0.45, both["value"]))
    quiet.loc[quiet["group"] == "none@heldout", "value"] = 2.4
    text = sweep_effects.describe_scale_check(sweep_effects.scale_check(quiet, "paper", metrics=["L2P"], tag="heldout"),
                                              "on the held-out content")
    assert "of the 0 beyond the seed spread in the sweep, 0 agree." in text
    assert "only on the held-out content, from one seed: L2P@30 +0.05 (spread 0.1), +0.4 on the held-out content" in text
    # With seeds of its own, the check is judged against its own spread (here 0.2 < 0.4).
    seeded = pd.concat([quiet, quiet[quiet["group"].str.endswith("@heldout")].assign(
        variant=lambda t: t["variant"].str.replace("-s0", "-s1"), seed=1, value=lambda t: t["value"] + 0.2)],
        ignore_index=True)
    row = sweep_effects.scale_check(seeded, "paper", metrics=["L2P"], tag="heldout").iloc[0]
    assert row["effect_at_heldout"] == pytest.approx(0.4) and row["seed_spread_at_heldout"] == pytest.approx(0.2)
    assert row["exceeds_at_heldout"] and bool(by_tag["heldout"]["exceeds_at_heldout"].isna().all())
    text = sweep_effects.describe_scale_check(sweep_effects.scale_check(seeded, "paper", metrics=["L2P"], tag="heldout"),
                                              "on the held-out content")
    assert "Beyond the seed spread on the held-out content (1): L2P@30 +0.05 (spread 0.1), +0.4 on the held-out " \
           "content (spread 0.2)." in text


def test_a_measurement_two_sections_share_is_counted_once():
    # foot skate at 30 frames, unchanged, is the benchmark's figure and both robustness sections'
    # unchanged case; the changed cases and the other metrics differ and stay.
    values = {("paper-s0", "paper"): 0.40, ("none-s0", "none"): 0.45}
    rows = []
    for (variant, group), skate in values.items():
        base = {"variant": variant, "group": group, "seed": 0, "method": "model"}
        rows += [{**base, "section": "benchmark", "metric": "foot_skate", "length": 30, "condition": None, "value": skate},
                 {**base, "section": "benchmark", "metric": "L2P", "length": 30, "condition": None, "value": skate * 3},
                 {**base, "section": "far_targets", "metric": "foot_skate", "length": np.nan, "condition": "1x", "value": skate},
                 {**base, "section": "far_targets", "metric": "foot_skate", "length": np.nan, "condition": "2x",
                  "value": skate + 0.1},
                 {**base, "section": "changed_duration", "metric": "foot_skate", "length": 30, "condition": "1x",
                  "value": skate},
                 {**base, "section": "changed_duration", "metric": "frames_late", "length": 30, "condition": "1x",
                  "value": skate},  # the same number, but another metric: not a repeat
                 {**base, "section": "unused", "metric": "foot_skate", "length": 30, "condition": None, "value": skate}]
    table = pd.DataFrame(rows)
    compared = (("benchmark", ["L2P", "foot_skate"]), ("far_targets", ["foot_skate"]),
                ("changed_duration", ["foot_skate", "frames_late"]))
    kept = sweep_effects.drop_repeated_measurements(table, compared)
    left = sorted(set(zip(kept["section"], kept["metric"], kept["condition"].fillna(""))))
    assert left == [("benchmark", "L2P", ""), ("benchmark", "foot_skate", ""), ("changed_duration", "frames_late", "1x"),
                    ("far_targets", "foot_skate", "2x")]
    assert len(kept) == 8  # two variants each
    # The notebooks' comparisons and checks count each measurement once the same way.
    comparison = sweep_effects.compare_sections(table, compared)
    assert list(comparison["section"]) == ["benchmark", "benchmark", "far_targets", "changed_duration"]
    assert sorted(comparison["difference"]) == pytest.approx([0.05, 0.05, 0.05, 0.15])
    assert list(sweep_effects.scale_check_sections(table, compared).columns)[-1] == "section"
    # If one variant's value differs, the two are different measurements and both stay.
    table.loc[(table["section"] == "far_targets") & (table["condition"] == "1x") & (table["group"] == "none"), "value"] = 0.46
    kept = sweep_effects.drop_repeated_measurements(table, compared)
    assert ((kept["section"] == "far_targets") & (kept["condition"] == "1x")).sum() == 2


def test_loss_flattening_measures_the_last_stretch_of_wall_clock():
    seconds = np.arange(0, 3601, 60.0)  # an hour, one logged point a minute, one length bin
    log = pd.DataFrame({"variant": "paper-s0", "group": "paper", "seed": 0, "seconds": seconds,
                        "step": np.arange(len(seconds)), "transition": 25,
                        "loss": 1.0 + np.exp(-seconds / 600.0)})
    rows = sweep_results.loss_flattening(log, last=0.25, window=1)
    assert list(rows["bin"]) == ["22-30 frames"] and rows["minutes"].iloc[0] == pytest.approx(60.0)
    before, end = 1.0 + np.exp(-2700 / 600.0), 1.0 + np.exp(-6.0)
    assert rows["loss_before"].iloc[0] == pytest.approx(before) and rows["loss_end"].iloc[0] == pytest.approx(end)
    assert rows["relative_drop"].iloc[0] == pytest.approx((before - end) / before)
    assert rows["drop_per_10_min"].iloc[0] == pytest.approx((before - end) / before * 10 / 15)
    flat = log.assign(loss=2.0)
    assert sweep_results.loss_flattening(flat, window=1)["drop_per_10_min"].iloc[0] == 0


def test_a_run_folder_that_a_process_still_trains_is_not_deleted(tmp_path, hold_lock):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "checkpoint.pt").write_text("weights")
    hold_lock(run_dir / ".lock")
    with pytest.raises(atomic.LockHeld, match="held by another process"):
        sweeps.prepare_run_dir(run_dir, {"iterations": 10})  # no marker: it would be emptied
    assert (run_dir / "checkpoint.pt").is_file()


def test_a_run_folder_nobody_trains_is_emptied_for_a_new_configuration(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "checkpoint.pt").write_text("weights")
    assert sweeps.prepare_run_dir(run_dir, {"iterations": 10}) is False
    assert sorted(path.name for path in run_dir.iterdir()) == [sweeps.RUN_MARKER]


def test_a_run_folder_is_resumed_however_its_path_was_spelled(tmp_path):
    run_dir = tmp_path / "run"
    parameters = {"iterations": 10, "seed": 0, "run_dir": "build/runs/x"}
    assert sweeps.prepare_run_dir(run_dir, parameters) is False
    (run_dir / "checkpoint.pt").write_text("weights")
    assert sweeps.prepare_run_dir(run_dir, {**parameters, "run_dir": "/elsewhere/build/runs/x"}) is True
    # A marker written before the folder's path left the identity still matches.
    marker = json.loads((run_dir / sweeps.RUN_MARKER).read_text())
    marker["identity"]["run_dir"] = "/work/main/build/runs/x"
    (run_dir / sweeps.RUN_MARKER).write_text(json.dumps(marker))
    assert sweeps.prepare_run_dir(run_dir, parameters) is True
    assert sweeps.prepare_run_dir(run_dir, {**parameters, "seed": 1}) is False  # another configuration is not


def test_one_configuration_per_group_and_the_robustness_table_in_the_groups_order():
    configs = {"paper-s0": {"seed": 0}, "paper-s1": {"seed": 1}, "none-s0": {"seed": 0, "target_noise": False},
               "paper@heldout-s0": {"split": "heldout-content"}, "constant": {"noise_decay": False}}
    assert sweep_results.config_per_group(configs) == {"paper": {"seed": 0}, "none": {"seed": 0, "target_noise": False},
                                                      "constant": {"noise_decay": False}}
    rows = [("paper", 0, "far_targets", "foot_skate", "", "2x", 0.4), ("paper", 1, "far_targets", "foot_skate", "", "2x", 0.6),
            ("none", 0, "far_targets", "foot_skate", "", "2x", 0.9), ("none", 0, "changed_duration", "foot_skate", 8, "", 1.5),
            ("none", 0, "benchmark", "L2P", 30, "", 9.0), ("constant", 0, "far_targets", "foot_skate", "", "2x", 7.0)]
    table = pd.DataFrame([{"variant": f"{g}-s{k}", "group": g, "seed": k, "section": s, "method": "model", "metric": m,
                           "length": n, "condition": c, "value": v} for g, k, s, m, n, c, v in rows])
    wide = sweep_results.robustness_wide(table, ["none", "paper"])
    assert list(wide.index) == ["none", "paper"]  # the order asked for; constant left out; the benchmark too
    assert wide.loc["paper", ("far_targets", "foot_skate", "target 2x")] == pytest.approx(0.5)  # the seeds' mean
    assert wide.loc["none", ("changed_duration", "foot_skate", "8 frames")] == pytest.approx(1.5)
    assert np.isnan(wide.loc["paper", ("changed_duration", "foot_skate", "8 frames")])


def test_the_paper_tables_rows_are_configurations_of_the_one_sampler():
    """RTN and RTN + skating loss differ from the method only in what the decoder drives and in
    the foot term; the method's seeds 0-2 at the sweeps' scale are the z_target sweep's paper
    setting (so they are copied, not retrained); five seeds of the headline pair."""
    rows = {v.name: v for v in sweeps.profile_variants("paper_tables", "full")}
    z_target = {v.name: v for v in sweeps.profile_variants("z_target", "full")}
    defaults = sweeps.sampler_defaults(SAMPLER_PY.parent)
    for seed in range(3):
        assert sweeps._effective(rows[f"paper-s{seed}"].parameters, defaults) == \
            sweeps._effective(z_target[f"paper-s{seed}"].parameters, defaults)
    method, rtn, skate = rows["paper-s0"].parameters, rows["rtn-s0"].parameters, rows["rtn_skate-s0"].parameters
    assert {k for k in set(rtn) | set(method) if rtn.get(k) != method.get(k)} == {"next_frame", "sampler_foot_loss"}
    assert rtn["next_frame"] == "direct" and rtn["sampler_foot_loss"] is False and skate["sampler_foot_loss"] is True
    assert sum(name.startswith("rtn-s") for name in rows) == 5 and sum(name.startswith("paper-s") for name in rows) == 5
    assert sum(name.startswith("rtn_skate-s") for name in rows) == 3
    assert {"rtn@1024-s0", "rtn@1024-s1", "rtn@heldout-s2", "paper@heldout-s0"} <= set(rows)


def test_a_variant_finished_in_a_worktree_lands_with_its_row_and_an_unfinished_one_is_refused(tmp_path):
    source, target = tmp_path / "worktree" / "reports", tmp_path / "main" / "reports"
    folder = source / "synthetic" / "ablations" / "z_target"
    (folder / "done-s1_data").mkdir(parents=True)
    (folder / "done-s1_data" / sweeps.DONE_MARKER).write_text("{}")
    (folder / "done-s1_data" / "summary.json").write_text(json.dumps(_summary(1)))
    (folder / "done-s1.html").write_text("<html>the full notebook-02 page</html>")
    (folder / "half-s1_data").mkdir()
    row = {"status": "ok", "wall_s": 12.0}
    (folder / "index.json").write_text(json.dumps({"dataset": "x", "notebooks": {"done-s1": row,
                                                                                  "half-s1": {"status": "failed"}}}))
    with pytest.raises(ValueError, match="half-s1 has not finished"):
        sweeps.land_variants("z_target", ["done-s1", "half-s1"], "synthetic", source, target)
    assert not (target / "synthetic" / "ablations" / "z_target").exists()  # nothing landed
    assert sweeps.land_variants("z_target", ["done-s1"], "synthetic", source, target) == ["done-s1"]
    landed = target / "synthetic" / "ablations" / "z_target"
    # Landed as the variant's light page, rendered from the data folder it brought.
    page = (landed / "done-s1.html").read_text()
    assert "z_target / done-s1" in page and 'class="result-card"' in page and "notebook-02" not in page
    assert json.loads((landed / "done-s1_data" / "summary.json").read_text()) == _summary(1)
    assert json.loads((landed / "index.json").read_text())["notebooks"] == {"done-s1": row}
    assert (landed / "index.html").is_file() and not list(landed.glob(".*landing"))


def test_a_retime_of_zero_rounds_keeps_the_latencies_an_earlier_quiet_run_timed(tmp_path):
    import pandas as pd

    from motion_transition.study.sweep_results import ROUND_LATENCIES, SweepNotebook

    def row(variant, metric, value, timed=""):
        return {"variant": variant, "group": variant, "seed": 0, "section": "realtime", "method": "model",
                "metric": metric, "length": None, "condition": None, "value": value, "timed": timed}
    table = pd.DataFrame([row("a", "ms_per_frame_median", 9.0), row("b", "ms_per_frame_median", 8.0)])
    earlier = pd.DataFrame([row("a", "ms_per_frame_median", 1.5, "here, alone, 10 interleaved rounds"),
                            row("a", ROUND_LATENCIES[0], 1.4, "here, alone, 10 interleaved rounds"),
                            row("b", "ms_per_frame_median", 7.0, "in its report")])
    earlier.to_csv(tmp_path / "t.csv", index=False)
    sweep = SweepNotebook.__new__(SweepNotebook)
    kept = sweep.retime(table.drop(columns="timed"), bench=None, rounds=0, previous=tmp_path / "t.csv")
    a = kept[(kept["variant"] == "a") & (kept["metric"] == "ms_per_frame_median")].iloc[0]
    assert a["value"] == 1.5 and a["timed"].startswith("here") and "kept from" in a["timed"]
    assert ((kept["variant"] == "a") & (kept["metric"] == ROUND_LATENCIES[0])).sum() == 1
    # b's earlier figure was its report's, not a quiet timing: its own report's figure stays.
    b = kept[(kept["variant"] == "b")].iloc[0]
    assert b["value"] == 8.0 and b["timed"] == "in its report"


def test_the_frontier_never_averages_latencies_of_two_cpus():
    from motion_transition.evaluation.latency import LatencyRecord

    def summary(seed, cpu, median, legacy):
        if legacy:   # the form notebook 02 committed before the latency records
            realtime = {"backend": "compact-int8", "batch": 1, "threads": 1, "frames": 600,
                        "ms_per_frame_median": median, "ms_per_frame_p90": 2 * median, "processor": cpu}
        else:
            realtime = LatencyRecord("compact-int8", cpu, 600, 1, 1, median, ms_per_frame_p90=2 * median).as_dict()
        return {"seed": seed, "realtime": realtime, "config": {"lstm_size": 256}}

    runs = [("lstm=256", 0, "CPU A", 0.5, True), ("lstm=256-s1", 1, "CPU A", 0.7, False),
            ("lstm=256-s2", 2, "CPU B", 0.3, True)]
    table = pd.DataFrame([row for name, seed, cpu, median, legacy in runs
                          for row in sweep_results.summary_rows(name, summary(seed, cpu, median, legacy))],
                         columns=sweep_results.TABLE_COLUMNS)
    medians = table[table["metric"] == "ms_per_frame_median"].set_index("variant")
    assert medians["condition"].to_dict() == {"lstm=256": "CPU A", "lstm=256-s1": "CPU A", "lstm=256-s2": "CPU B"}
    assert sweep_results.timing_cpu(table) == "CPU A"      # the CPU that timed the most seeds
    frontier = sweep_results.size_frontier(table)
    assert frontier.loc["lstm=256", "ms_per_frame_median"] == pytest.approx(0.6)  # CPU B's 0.3 left out
    assert frontier.loc["lstm=256", "ms_per_frame_p90"] == pytest.approx(1.2)
    assert frontier.loc["lstm=256", "latency_cpu"] == "CPU A" and frontier.loc["lstm=256", "latency_seeds"] == 2
    assert frontier.loc["lstm=256", "n_seeds"] == 3
    other = sweep_results.size_frontier(table, cpu="CPU B")
    assert other.loc["lstm=256", "ms_per_frame_median"] == pytest.approx(0.3)
    assert other.loc["lstm=256", "latency_seeds"] == 1
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    sweep_plots.plot_frontier(ax, frontier, "ms_per_frame_p90")
    assert ax.get_xlabel().endswith("one thread on CPU A)")    # the axis names the one CPU it shows
    assert sweep_results.budget_text(frontier, 1.0) == (
        "Within 1 ms per frame here (the median over all rounds, on CPU A): LSTM 256 (0.600 ms).")
    plt.close(fig)
