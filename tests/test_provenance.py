"""Provenance in one place: each committed report's date, revision, training host and time, read
from what it committed, and docs/provenance.md kept equal to them."""

from __future__ import annotations

import json
from pathlib import Path

from motion_transition.study import provenance

ROOT = Path(__file__).resolve().parents[1]


def _write(path: Path, value) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(value) if not isinstance(value, str) else value)


def test_rows_come_from_each_report_s_index_row_summary_and_marker(tmp_path):
    reports = tmp_path / "reports"
    study = reports / "d"
    sampler = {"schedule": {"training_seconds": 600.0, "iterations_done": 2000,
                            "hardware": {"processor": "Test CPU", "torch_threads": 1}}}
    manifold = {"iterations": {"elapsed_seconds": 90.0, "steps_done": 300}, "hardware": {"processor": "Other CPU",
                                                                                      "torch_threads": 2}}
    _write(study / "index.json", {"notebooks": {
        "01_manifold": {"status": "ok", "date": "2026-01-02T03:04:05+00:00", "html": "01_manifold.html",
                        "data_dir": "01_manifold_data/"},
        "02_sampler": {"status": "ok", "date": "2026-01-03T00:00:00+00:00", "revision": "abcdef123456",
                       "html": "02_sampler.html", "data_dir": "02_sampler_data/"},
        "03_evaluation": {"status": "failed"}}})
    _write(study / "01_manifold_data" / "summary.json", manifold)
    _write(study / "01_manifold.html", "<p>revision <code>0123456789ab-dirty</code></p>")  # the row predates the field
    _write(study / "02_sampler_data" / "summary.json", sampler)
    sweep = study / "ablations" / "z_target"
    _write(sweep / "index.json", {"notebooks": {"paper-s0": {"status": "ok", "date": "2026-01-04T00:00:00+00:00",
                                                             "html": "paper-s0.html", "data_dir": "paper-s0_data/"}}})
    _write(sweep / "paper-s0_data" / "summary.json", sampler)
    _write(sweep / "paper-s0_data" / "sweep_done.json", {"copied_from": "reports/d/ablations/z_dt/paper-s0_data"})
    _write(study / "experiments" / "kl" / "01_manifold_data" / "summary.json", manifold)
    _write(study / "experiments" / "kl" / "01_manifold.html", "<p>no revision here</p>")

    table = provenance.provenance_rows(reports).set_index("report")
    assert list(table.index) == ["reports/d/01_manifold.html", "reports/d/02_sampler.html",
                                 "reports/d/ablations/z_target/paper-s0.html", "reports/d/experiments/kl/01_manifold.html"]
    assert table.loc["reports/d/01_manifold.html"].to_dict() == {
        "made": "2026-01-02", "revision": "0123456789ab-dirty", "trained on": "Other CPU", "threads": 2,
        "training (min)": 1.5, "iterations": 300, "copied from": ""}
    assert table.loc["reports/d/02_sampler.html", "revision"] == "abcdef123456"
    assert table.loc["reports/d/02_sampler.html", "training (min)"] == 10.0
    assert table.loc["reports/d/ablations/z_target/paper-s0.html", "copied from"] == "reports/d/ablations/z_dt/paper-s0_data"
    assert table.loc["reports/d/experiments/kl/01_manifold.html", "revision"] == ""
    page = provenance.render(table.reset_index())
    assert "## `reports/d/experiments/`" in page and "| kl/01_manifold.html |  |  | Other CPU | 2 | 1.5 | 300 |  |" in page


def test_the_committed_provenance_document_is_the_one_the_reports_give():
    expected = provenance.render(provenance.provenance_rows(ROOT / "reports"))
    committed = (ROOT / provenance.DOC).read_text(encoding="utf-8")
    assert committed == expected, "docs/provenance.md is stale: python -m motion_transition.study.provenance"
