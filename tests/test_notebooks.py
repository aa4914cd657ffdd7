"""CI executes every notebook of the study on the tiny profile (synthetic data, token budgets).

This is the slow test of the suite (minutes): it runs the same command as the README's first
one, into a temporary reports folder, and checks that each notebook rendered without error.
"""

import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The reports that open with a result card: every one.
CARDED = ("00_data", "01_manifold", "02_sampler", "03_evaluation", "04_ablation_z_target", "05_ablation_z_dt",
          "06_training_speed", "07_size_sweep", "08_paper_tables", "09_planted_feet")


def _snapshot(folder: Path) -> dict:
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()} if folder.exists() else {}


def test_tiny_study_executes_every_notebook(tmp_path):
    reports, build = tmp_path / "reports", tmp_path / "build"
    # The study that `make study` published lives in build/; the test runs in its own folders
    # and must leave that one as it was.
    published = _snapshot(ROOT / "build" / "runs" / "synthetic")
    proc = subprocess.run([sys.executable, "-m", "motion_transition.study", "--profile", "tiny",
                           "--reports-dir", str(reports), "--build-dir", str(build)],
                          cwd=ROOT, capture_output=True, text=True, timeout=3600)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    notebooks = sorted(p.stem for p in (ROOT / "notebooks").glob("[0-9][0-9]_*.py"))
    rows = json.loads((reports / "synthetic" / "index.json").read_text())["notebooks"]
    assert len(notebooks) >= 4
    for name in notebooks:
        html = reports / "synthetic" / f"{name}.html"
        assert html.exists(), f"{name} was not rendered"
        text = html.read_text()
        assert "Traceback (most recent call last)" not in text, f"{name} shows a traceback"
        assert rows[name]["status"] == "ok"
        # A report, not an executed notebook: no code, no stderr block, nothing from the internet.
        assert not re.search(r'class="[^"]*\bhighlight\b', text), f"{name} shows code"  # code cells' inputs
        assert 'data-mime-type="application/vnd.jupyter.stderr"' not in text, f"{name} shows a stderr block"
        assert not re.search(r"<(script|link)[^>]*(src|href)=[\"']https?://|import\([\"']https?://", text), \
            f"{name} loads a resource from the internet"
    for name in CARDED:
        assert "result-card" in (reports / "synthetic" / f"{name}.html").read_text(), f"{name} has no result card"
        assert (reports / "synthetic" / f"{name}_data" / "card.json").is_file()
    front = (reports / "synthetic" / "index.html").read_text()
    assert "Run status" in front and "README" in front
    assert (build / "runs" / "synthetic" / "manifold" / "checkpoint.pt").exists()
    assert (build / "runs" / "synthetic" / "ablations" / "z_target").is_dir()
    assert _snapshot(ROOT / "build" / "runs" / "synthetic") == published
    _draw_again_without_the_run_folders(reports, build, tmp_path)


def _draw_again_without_the_run_folders(reports, build, tmp_path):
    """What `make reports` does for the real reports: 01 and 02 drawn again in a build folder
    with no run folder, from the releases and the figure data the first pass committed."""
    releases = build / "runs" / "synthetic" / "release"
    again_reports, again_build = tmp_path / "again" / "reports", tmp_path / "again" / "build"
    for notebook, extra in (("01_manifold", []),
                            ("02_sampler", ["-p", f"manifold_checkpoint={releases / 'manifold.pt'}"])):
        kind = notebook.split("_")[1]
        kind = "manifold" if kind == "manifold" else "sampler"
        proc = subprocess.run([sys.executable, "-m", "motion_transition.study", "--profile", "tiny", "--notebooks",
                               notebook, "--reports-dir", str(again_reports), "--build-dir", str(again_build),
                               "-p", "restore_release=true", "-p", f"release_checkpoint={releases / (kind + '.pt')}",
                               "-p", f"committed_dir={reports / 'synthetic' / (notebook + '_data')}", *extra],
                              cwd=ROOT, capture_output=True, text=True, timeout=1800)
        assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
        page = (again_reports / "synthetic" / f"{notebook}.html").read_text()
        assert "Drawn again from the release" in page and "result-card" in page
        committed = (reports / "synthetic" / f"{notebook}_data" / "losses.csv").read_bytes()
        assert (again_reports / "synthetic" / f"{notebook}_data" / "losses.csv").read_bytes() == committed
    assert not (again_build / "runs" / "synthetic" / "manifold" / "checkpoint.pt").exists()   # nothing trained
    # 06 drawn again from the runs it committed: the same tables, no run folder written.
    speed_data = reports / "synthetic" / "06_training_speed_data"
    proc = subprocess.run([sys.executable, "-m", "motion_transition.study", "--profile", "tiny", "--notebooks",
                           "06_training_speed", "--reports-dir", str(again_reports), "--build-dir", str(again_build),
                           "-p", "redraw_committed=true", "-p", f"committed_dir={speed_data}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    page = (again_reports / "synthetic" / "06_training_speed.html").read_text()
    assert "Drawn again from the runs this report committed" in page and "result-card" in page
    for name in ("summary.csv", "loss_per_minute.csv"):
        assert (again_reports / "synthetic" / "06_training_speed_data" / name).read_bytes() == (speed_data / name).read_bytes()
    assert not (again_build / "runs" / "synthetic" / "speed").exists()


def test_every_notebook_enters_the_repository_root_first():
    # Jupyter starts a kernel in notebooks/; every path of the study is relative to the root.
    import jupytext

    for path in sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.py")):
        cells = [c for c in jupytext.read(path).cells if c.cell_type == "code"]
        assert "parameters" in cells[0].metadata.get("tags", []), path.name
        assert "enter_root()" in cells[1].source.split("\n", 3)[2], path.name
