"""A sweep variant's light page, rendered from its data folder alone: its card's figures against
figures worked out by hand, nothing loaded from outside the page, and bad folders refused."""

from __future__ import annotations

import html
import json
import re
from pathlib import Path

import pytest

from motion_transition.study.cards import variant_card
from motion_transition.study.variant_pages import render_variant_page, write_variant_page


def _summary():
    lengths = ("5", "15", "30", "45")
    return {
        "config": {"lstm_size": 512, "target_noise_std": 0.5},
        "schedule": {"iterations_done": 1500, "iterations_planned": 2000, "paper_iterations": 300000,
                     "fraction_of_paper": 0.005, "batch_size": 128, "training_seconds": 1800.0,
                     "hardware": {"processor": "Test CPU", "torch_threads": 1}},
        "benchmark": {"model": {"L2P": dict(zip(lengths, (0.5, 1.0, 1.5, 2.0))),
                                "foot_skate": dict(zip(lengths, (0.4, 0.6, 0.8, 1.0))),
                                "arrival_cm": dict(zip(lengths, (1.0, 2.0, 3.0, 4.0)))},
                      "interp": {"L2P": dict(zip(lengths, (1.0, 2.5, 3.0, 4.0))),
                                 "arrival_cm": dict(zip(lengths, (0.5, 0.5, 0.5, 0.5)))},
                      "ground_truth": {"foot_skate": dict(zip(lengths, (0.2, 0.2, 0.4, 0.5)))},
                      "n_windows": 7},
        "changed_duration": [{"method": "model", "frames": 45, "speed": "0.666667x", "foot_skate": 0.3,
                              "last_frame_to_target_cm": 2.0, "frames_late": 1.0}],
    }


def _folder(tmp_path, summary=None, losses=True):
    data = tmp_path / "v-s0_data"
    data.mkdir(parents=True)
    (data / "summary.json").write_text(json.dumps(summary or _summary()))
    (data / "sweep_done.json").write_text(json.dumps({"date": "2026-12-23", "trained_in": "build/runs/x/v-s0"}))
    if losses:
        (data / "losses.csv").write_text("step,loss\n" + "".join(f"{10 * k},{1.0 / k}\n" for k in range(1, 30)))
    return data


def test_the_card_gives_the_run_s_ratios_and_its_budget():
    entry = variant_card(_summary())
    # By hand: L2P 0.5/1.0, 1.0/2.5, 1.5/3.0; foot skate 0.4/0.2, 0.6/0.2, 0.8/0.4.
    assert entry["answer"].startswith("L2P 0.50 / 0.40 / 0.50 of Interpolation's at 5 / 15 / 30 frames")
    assert "2.0 / 3.0 / 2.0× the ground truth's" in entry["answer"]
    assert "1,500 of 2,000 iterations of batch 128 (0.50 % of the paper's 300,000), 30.0 min" in entry["budget"]


def test_the_page_holds_its_figures_and_loads_nothing_from_outside(tmp_path):
    page = render_variant_page(_folder(tmp_path), "z_target", "v-s0", "a variant")
    assert "<script" not in page and not re.search(r"(src|href)=\"https?://", page)
    assert "0.67×" in page and "0.666667x" not in page      # the speed factor, readable
    assert "<p>a variant</p>" in page and "<td>1.500</td>" in page and "<td>0.400</td>" in page
    assert "data:image/png;base64," in page                 # the loss figure travels inside the page
    assert "build/runs/x/v-s0" in page and "Test CPU" in page
    assert "<img" not in render_variant_page(_folder(tmp_path / "no-log", losses=False), "z_target", "v-s0")


def test_a_folder_without_a_readable_summary_is_refused_by_name(tmp_path):
    data = tmp_path / "broken_data"
    data.mkdir()
    (data / "summary.json").write_text("{not json")
    with pytest.raises(ValueError, match="summary.json"):
        render_variant_page(data, "z_target", "broken")
    empty = dict(_summary(), benchmark={})
    with pytest.raises(ValueError, match="no benchmark"):
        render_variant_page(_folder(tmp_path / "empty", empty), "z_target", "empty")


def test_writing_a_page_never_replaces_what_is_not_a_regular_file(tmp_path):
    data = _folder(tmp_path)
    folder = tmp_path / "v-s0.html"
    folder.mkdir()
    with pytest.raises(ValueError, match="not a regular file"):
        write_variant_page(data, folder, "z_target", "v-s0")
    assert folder.is_dir()
    page = write_variant_page(data, tmp_path / "page.html", "z_target", "v-s0")
    assert page.read_text().startswith("<!DOCTYPE html>")


def test_a_sampler_experiment_gets_the_same_page_linking_the_study(tmp_path):
    from motion_transition.study.variant_pages import write_experiment_pages

    experiment = tmp_path / "experiments" / "loss-units-cm"
    data = _folder(experiment)
    data.rename(experiment / "02_sampler_data")
    (tmp_path / "experiments" / "kl-warmup" / "01_manifold_data").mkdir(parents=True)  # no summary: no page
    pages = write_experiment_pages(tmp_path)
    assert pages == [experiment / "02_sampler.html"]
    page = pages[0].read_text()
    assert 'href="../../index.html"' in page and "sweep" not in page.split("<h1>")[0]


def test_a_manifold_experiment_gets_a_page_of_its_own_committed_figures(tmp_path):
    import shutil

    import pandas as pd

    from motion_transition.study.cards import manifold_card
    from motion_transition.study.variant_pages import MANIFOLD_HORIZONS, write_experiment_pages

    # A committed report's figure data (reports/synthetic/ is the tiny study's, never committed).
    committed = Path(__file__).resolve().parents[1] / "reports" / "bandai-namco-2" / "01_manifold_data"
    data = tmp_path / "experiments" / "kl-warmup" / "01_manifold_data"
    shutil.copytree(committed, data)
    (pages,) = [write_experiment_pages(tmp_path)]
    assert pages == [data.parent / "01_manifold.html"]
    page = pages[0].read_text()
    summary = json.loads((committed / "summary.json").read_text())
    assert html.escape(manifold_card(summary)["answer"]) in page
    horizons = pd.read_csv(committed / "horizon_errors.csv", index_col="horizon")
    for h in MANIFOLD_HORIZONS:
        if h in horizons.index:  # the rollout's error at that horizon, as committed, to 2 digits
            assert f"{horizons.loc[h, 'posterior']:.2f}" in page.split(f"<th>{h} frame")[1].split("</tr>")[0]
    assert "<script" not in page and "http" not in page and "scheduled-sampling ramp" in page


def test_readable_tables_name_their_units_and_speeds():
    import pandas as pd

    from motion_transition.study.variant_pages import readable

    table = pd.DataFrame({"frames": [45], "speed": ["0.666667x"], "method": ["model"], "foot_skate": [0.3]})
    out = readable(table.set_index(["frames", "speed", "method"]))
    assert list(out.columns) == ["foot skate (cm/frame)"]
    assert out.index[0] == (45, "0.67×", "the sampler")
    by_group = readable(pd.DataFrame({"group": ["walk"], "n_windows": [71], "L2P": [0.8]}).set_index(["group", "n_windows"]))
    assert list(by_group.index.names) == ["group", "windows"]   # the levels' names in words too


def test_notebook_02_s_card_sets_the_paper_s_ratios_beside_the_run_s():
    entry = variant_card(_summary(), "q", note="", against_paper=True)
    name, value = entry["figures"][-1]
    assert "LaFAN1" in name
    # The paper's Table 1: L2P .20 / .56 / 1.12 over Interpolation's .37 / 1.24 / 2.31; foot skate
    # .244 / .343 / .469 over the ground truth's .162 / .141 / .143.
    assert value == "0.54 / 0.45 / 0.48; 1.5 / 2.4 / 3.3"
    assert not entry["answer"].endswith("seeds.")   # 02's own run: no sweep note


def test_tidy_tables_have_row_labels_no_empty_rows_and_readable_names():
    import pandas as pd

    from motion_transition.study.variant_pages import tidy

    frame = pd.DataFrame({"method": ["interp", "model", "ground_truth"], "frames": [5, 5, 5],
                          "foot_skate": [0.12345, 0.5, None], "L2P": [1.0, 0.54321, None], "unused": [None] * 3})
    shown = tidy(frame.drop(index=2).assign(unused=None), 2, index=("method", "frames"))
    assert list(shown.index) == [("Interpolation", 5), ("the sampler", 5)]
    assert list(shown.columns) == ["foot skate (cm/frame)", "L2P"]  # the all-empty column gone
    assert shown.loc[("the sampler", 5), "L2P"] == 0.54
    wide = pd.DataFrame({"model": [1.0, None], "interp": [2.0, None]}, index=["L2P", "NPSS"])
    assert list(tidy(wide).index) == ["L2P"]  # a row without a figure is dropped
    partial = pd.DataFrame({"model": [1.0, None], "interp": [2.0, 3.0]}, index=["L2P", "NPSS"])
    assert tidy(partial).loc["NPSS", "the sampler"] == "–"
