"""Tests of the notebook runner (motion_transition.study) and the run profiles.

The fixture notebooks in tests/fixtures/notebooks/ are run once through the command line
(00_hello succeeds, 01_boom raises in its 3rd cell, 02_never must then not run) and once more
through run_study; everything else is checked without a kernel.
"""

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import nbformat
import pytest

from motion_transition.study import notebooks as study_notebooks, profiles, reports as study_reports, runner as study
from motion_transition.util.repository import BUILD_DIR_ENV


@pytest.fixture(autouse=True)
def _restore_build_dir_setting():
    """``main(["--build-dir", ...])`` exports the folder to its notebooks through the
    environment; a test that calls it in-process must not hand it on to the next test."""
    before = os.environ.get(BUILD_DIR_ENV)
    yield
    if before is None:
        os.environ.pop(BUILD_DIR_ENV, None)
    else:
        os.environ[BUILD_DIR_ENV] = before

FIXTURES = Path(__file__).parent / "fixtures" / "notebooks"
REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- one CLI run


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """Run the fixture notebooks through the command line, from an unrelated cwd."""
    base = tmp_path_factory.mktemp("study")
    reports, build = base / "reports", base / "build"
    command = [
        sys.executable, "-m", "motion_transition.study",
        "--notebooks-dir", str(FIXTURES),
        "--reports-dir", str(reports),
        "--build-dir", str(build),
        "-p", "greeting=hi there",
        "-p", "unknown_knob=3",
    ]  # fmt: skip
    done = subprocess.run(command, cwd=base, capture_output=True, text=True, timeout=300)
    return done, reports / "synthetic", build


def test_failing_cell_exits_non_zero_naming_notebook_and_cell(cli_run):
    done, _, _ = cli_run
    assert done.returncode == 1, done.stderr
    message = done.stderr[done.stderr.index("study: notebook 01_boom failed") :]
    assert "cell 2 (0-based; cell #3 of 01_boom.py)" in message
    assert 'raise ValueError("boom from the fixture")' in message
    assert "ValueError: boom from the fixture" in message


def test_parameters_are_injected_in_the_repo_root_and_the_venv_kernel(cli_run):
    _, reports, build = cli_run
    facts = json.loads((reports / "00_hello_data" / "hello.json").read_text())
    assert facts["greeting"] == "hi there"  # -p, a string since it is not JSON
    # --build-dir moves the profile's "{build}" paths with it.
    assert facts["dataset"] == "synthetic" and facts["data_path"] == str(build / "synthetic")
    assert facts["profile"] == "tiny"
    assert Path(facts["cwd"]) == study.REPO_ROOT
    assert facts["prefix"] == sys.prefix  # the kernel runs in this interpreter's environment
    # A notebook that declares reports_dir gets the run's reports folder (not its staged data's).
    assert Path(facts["reports_dir"]) == reports.parent


def test_undeclared_parameters_are_ignored_with_a_warning(cli_run):
    done, reports, _ = cli_run
    warning = next(line for line in done.stderr.splitlines() if line.startswith("warning: 00_hello"))
    assert "seed" in warning and "unknown_knob" in warning
    _, _, build = cli_run
    # Reports are HTML only; the executed notebook is kept in the build folder.
    assert not (reports / "00_hello.ipynb").exists()
    ran_with = nbformat.read(build / "executed" / "synthetic" / "00_hello.ipynb", as_version=4).metadata.papermill.parameters
    assert "unknown_knob" not in ran_with and "seed" not in ran_with


def test_html_has_no_prompts_and_reports_no_tracebacks(cli_run):
    _, reports, _ = cli_run
    page = (reports / "00_hello.html").read_text()
    body = page[page.index("<body") :]  # the head's CSS mentions "Out[]" in a comment
    assert "hi there, synthetic" in body  # the last cell's output
    assert "In [" not in body and "Out[" not in body and "Prompt" not in body
    for path in reports.rglob("*"):
        if path.is_file():
            assert "Traceback" not in path.read_text(errors="replace"), path


def test_failed_notebook_goes_to_build_not_reports(cli_run):
    _, reports, build = cli_run
    assert not (reports / "01_boom.html").exists() and not (reports / "01_boom.ipynb").exists()
    failed = nbformat.read(build / "failed" / "01_boom.ipynb", as_version=4)
    assert any(o.output_type == "error" for c in failed.cells for o in c.get("outputs", []))
    # The runner stops at the first failure.
    assert not list(reports.parent.rglob("ran.txt"))
    assert not (reports / "02_never.html").exists()


def test_a_failed_run_leaves_the_published_report_data_alone(cli_run, tmp_path):
    _, first_reports, _ = cli_run
    reports, build = tmp_path / "reports" / "synthetic", tmp_path / "build"
    shutil.copytree(first_reports.parent, reports.parent)
    base = tmp_path
    published = reports / "00_hello_data" / "hello.json"
    before = published.read_text()
    row_before = json.loads((reports / "index.json").read_text())["notebooks"]["00_hello"]
    command = [sys.executable, "-m", "motion_transition.study", "--notebooks-dir", str(FIXTURES),
               "--reports-dir", str(reports.parent), "--build-dir", str(build), "--notebooks", "00_hello",
               "-p", "greeting=second", "-p", "fail=true"]
    done = subprocess.run(command, cwd=base, capture_output=True, text=True, timeout=300)
    assert done.returncode == 1
    assert published.read_text() == before   # the failed run wrote its data into staging only
    assert json.loads(before)["greeting"] == "hi there"
    assert json.loads((build / "failed" / "00_hello_data" / "hello.json").read_text())["greeting"] == "second"
    assert not list((build / "staging").iterdir())   # the run's scratch folder is gone
    # The index still says what the published report is; the failure is recorded beside it.
    row = json.loads((reports / "index.json").read_text())["notebooks"]["00_hello"]
    failure = row.pop("last_failure")
    assert row == row_before
    assert failure["error"] == "cell 2: RuntimeError: asked to fail after writing its data"
    assert failure["parameters"]["greeting"] == "second" and failure["parameters"]["fail"] is True
    assert "last run failed" in (reports / "index.html").read_text()


def test_two_runs_at_once_into_different_reports_folders_keep_their_own_data(tmp_path):
    build = tmp_path / "build"

    def command(reports, greeting, *extra):
        return [sys.executable, "-m", "motion_transition.study", "--notebooks-dir", str(FIXTURES),
                "--reports-dir", str(reports), "--build-dir", str(build), "--notebooks", "00_hello",
                "-p", f"greeting={greeting}", *extra]

    go = tmp_path / "go"
    first = subprocess.Popen(command(tmp_path / "first", "first", "-p", f"wait_for={go}"), cwd=tmp_path,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120   # until the first run has staged its data and waits
        while not list((build / "staging").glob("*/00_hello_data/hello.json")):
            assert first.poll() is None and time.monotonic() < deadline, first.communicate()
            time.sleep(0.1)
        second = subprocess.run(command(tmp_path / "second", "second"), cwd=tmp_path, capture_output=True,
                                text=True, timeout=300)
        assert second.returncode == 0, second.stderr[-2000:]
    finally:
        go.touch()
        out, err = first.communicate(timeout=300)
    assert first.returncode == 0, err[-2000:]
    for name in ("first", "second"):
        data = json.loads((tmp_path / name / "synthetic" / "00_hello_data" / "hello.json").read_text())
        assert data["greeting"] == name


def test_index_lists_each_notebook_run(cli_run):
    _, reports, _ = cli_run
    rows = json.loads((reports / "index.json").read_text())["notebooks"]
    assert set(rows) == {"00_hello", "01_boom"}
    hello, boom = rows["00_hello"], rows["01_boom"]
    assert hello["status"] == "ok" and hello["html"] == "00_hello.html"
    assert hello["data_dir"] == "00_hello_data/" and hello["parameters"]["greeting"] == "hi there"
    assert hello["ignored"] == ["seed", "unknown_knob"]
    # 01_boom has no report: its row is a failure's, with the failure itself beside the status.
    assert boom["status"] == "failed" and "html" not in boom
    assert boom["last_failure"]["error"] == "cell 2: ValueError: boom from the fixture"
    page = (reports / "index.html").read_text()
    assert 'href="00_hello.html"' in page and 'href="00_hello_data/"' in page


def test_one_progress_line_per_notebook(cli_run):
    done, _, _ = cli_run
    lines = done.stdout.splitlines()
    assert lines[0].startswith("[1/3] 00_hello ... ok in ") and lines[0].endswith(" s")
    assert lines[1].startswith("[2/3] 01_boom ... failed in ")


def test_rerunning_one_notebook_keeps_the_other_rows(cli_run, tmp_path):
    _, reports, _ = cli_run
    shutil.copytree(reports.parent, tmp_path / "reports")
    paths = study.StudyPaths.default(
        notebooks_dir=FIXTURES, reports_dir=tmp_path / "reports", build_dir=tmp_path / "build"
    )
    (results,) = study.run_study("tiny", names=["00"], paths=paths)
    assert results.ok
    dataset_dir = tmp_path / "reports" / "synthetic"
    rows = json.loads((dataset_dir / "index.json").read_text())["notebooks"]
    assert rows["01_boom"]["status"] == "failed"  # untouched
    assert rows["00_hello"]["date"] == results.date
    # The data folder holds this run's files only: no -p greeting this time.
    assert json.loads((dataset_dir / "00_hello_data" / "hello.json").read_text())["greeting"] == "hello"


# --------------------------------------------------------------------------- without a kernel


@pytest.mark.parametrize(
    "text, expected",
    [
        ("seed=3", ("seed", 3)),
        ("rate=1e-3", ("rate", 0.001)),
        ("flag=true", ("flag", True)),
        ("cap=null", ("cap", None)),
        ("name=walk", ("name", "walk")),
        ('name="3"', ("name", "3")),
        ("sizes=[1, 2]", ("sizes", [1, 2])),
        ("path=a=b", ("path", "a=b")),
    ],
)
def test_parse_override(text, expected):
    assert study.parse_override(text) == expected


@pytest.mark.parametrize("text", ["seed", "=3", "not-a-name=1"])
def test_parse_override_rejects_malformed(text):
    with pytest.raises(ValueError):
        study.parse_override(text)


def test_notebook_parameters_layers_common_notebook_and_overrides():
    params = profiles.notebook_parameters("tiny", "01_manifold", {"seed": 7})
    assert params["dataset"] == "synthetic" and params["data_path"] == "build/synthetic"
    assert params["seed"] == 7 and params["profile"] == "tiny"
    assert "stage1_iterations" in params  # a per-notebook knob
    full = profiles.notebook_parameters("full", "00_data")
    assert full["data_path"] == "../shared/data/bandai-namco-2/data.zip"
    assert "stage1_iterations" not in full


def test_notebook_parameters_returns_copies():
    profiles.notebook_parameters("tiny", "01_manifold")["stage1_iterations"] = 10**6
    assert profiles.PROFILES["tiny"]["notebooks"]["01_manifold"]["stage1_iterations"] != 10**6


def test_switching_dataset_switches_its_default_path():
    params = profiles.notebook_parameters("full", "00_data", {"dataset": "synthetic"})
    assert params["data_path"] == "build/synthetic"
    given = profiles.notebook_parameters("full", "00_data", {"dataset": "mocap-elsewhere", "data_path": "x"})
    assert given["data_path"] == "x"
    with pytest.raises(ValueError, match="data_path"):
        profiles.notebook_parameters("full", "00_data", {"dataset": "mocap-elsewhere"})


def test_notebook_parameters_rejects_bad_input():
    with pytest.raises(KeyError, match="tiny"):
        profiles.notebook_parameters("huge", "00_data")
    with pytest.raises(ValueError, match="output_dir"):
        profiles.notebook_parameters("tiny", "00_data", {"output_dir": "x"})


def test_select_notebooks_by_stem_or_number_in_name_order():
    available = study_notebooks.discover_notebooks(FIXTURES)
    assert [p.stem for p in available] == ["00_hello", "01_boom", "02_never"]
    chosen = study_notebooks.select_notebooks(available, ["02", "00_hello"])
    assert [p.stem for p in chosen] == ["00_hello", "02_never"]
    with pytest.raises(ValueError, match="available"):
        study_notebooks.select_notebooks(available, ["07"])


def test_declared_parameters_come_from_the_tagged_cell(tmp_path):
    converted = study_notebooks.convert_notebook(FIXTURES / "00_hello.py", tmp_path)
    declared = study_notebooks.declared_parameters(converted)
    assert declared == {"dataset", "data_path", "profile", "output_dir", "greeting", "fail", "wait_for", "reports_dir"}


def _ok_and_failed_results():
    """An ok run of a notebook, then a failed run of it with other parameters."""
    ok = study.NotebookResult(
        "01_x", "ok", 2.0, "2024-01-01T00:00:00+00:00", "full", {"seed": 0}, html=Path("01_x.html"),
        ipynb=Path("01_x.ipynb"), data_dir=Path("01_x_data"),
    )  # fmt: skip
    failed = study.NotebookResult(
        "01_x", "failed", 1.0, "2024-02-01T00:00:00+00:00", "tiny", {"seed": 7},
        failure=study.CellFailure(4, "fit()", "RuntimeError", "nan loss\nat step 12"),
    )  # fmt: skip
    return ok, failed


def test_a_failure_keeps_the_published_row_and_records_itself_beside_it():
    ok, failed = _ok_and_failed_results()
    published = study_reports.index_row(ok)
    row = study_reports.index_row(failed, published)
    assert {key: value for key, value in row.items() if key != "last_failure"} == published
    assert row["last_failure"] == {"date": "2024-02-01T00:00:00+00:00", "error": "cell 4: RuntimeError: nan loss",
                                   "wall_s": 1.0, "profile": "tiny", "parameters": {"seed": 7}}
    assert study_reports.index_row(failed) == {"status": "failed", "last_failure": row["last_failure"]}
    assert study_reports.index_row(ok, row) == published   # a later ok run is the news again


def test_the_index_page_shows_a_last_failure_discreetly(tmp_path):
    ok, failed = _ok_and_failed_results()
    dataset_dir = tmp_path / "synthetic"
    study_reports.update_index(dataset_dir, "synthetic", ok)
    study_reports.update_index(dataset_dir, "synthetic", failed)
    row = json.loads((dataset_dir / "index.json").read_text())["notebooks"]["01_x"]
    assert row["status"] == "ok" and row["parameters"] == {"seed": 0} and row["last_failure"]["parameters"] == {"seed": 7}
    page = (dataset_dir / "index.html").read_text()
    assert '<span class="ok">ok</span><details class="last-failure"><summary>last run failed, 2024-02-01' in page
    assert "cell 4: RuntimeError: nan loss" in page and 'href="01_x.html"' in page


def test_check_pairing_and_sync(tmp_path):
    for py in FIXTURES.glob("*.py"):
        shutil.copy(py, tmp_path)
    assert len(study_notebooks.check_pairing(tmp_path)) == 3  # no .ipynb yet
    assert len(study_notebooks.sync_notebooks(tmp_path)) == 3
    assert study_notebooks.check_pairing(tmp_path) == []
    assert study_notebooks.sync_notebooks(tmp_path) == []  # in step: nothing rewritten

    stale = tmp_path / "01_boom.ipynb"
    nb = nbformat.read(stale, as_version=4)
    nb.cells[1].source = "ready = False"
    nbformat.write(nb, stale)
    run = tmp_path / "02_never.ipynb"
    nb = nbformat.read(run, as_version=4)
    nb.cells[-1].outputs = [nbformat.v4.new_output("stream", text="ran\n")]
    nbformat.write(nb, run)
    (tmp_path / "09_orphan.ipynb").write_text(nbformat.writes(nbformat.v4.new_notebook()))

    problems = study_notebooks.check_pairing(tmp_path)
    assert any(p.startswith("01_boom.ipynb: out of date") for p in problems)
    assert any(p.startswith("02_never.ipynb: carries outputs") for p in problems)
    assert any(p.startswith("09_orphan.ipynb") for p in problems)
    assert len(problems) == 3

    assert sorted(p.name for p in study_notebooks.sync_notebooks(tmp_path)) == ["01_boom.ipynb", "02_never.ipynb"]
    assert study_notebooks.check_pairing(tmp_path) == ["09_orphan.ipynb: has no 09_orphan.py, the source of truth"]


def test_sync_from_the_command_line(tmp_path):
    shutil.copy(FIXTURES / "00_hello.py", tmp_path)
    assert study.main(["--notebooks-dir", str(tmp_path), "--sync"]) == 0
    nb = nbformat.read(tmp_path / "00_hello.ipynb", as_version=4)
    assert nb.cells[1].metadata.tags == ["parameters"]
    assert nb.metadata.kernelspec.name == "python3"


def test_unknown_notebook_is_a_usage_error(tmp_path, capsys):
    argv = ["--notebooks-dir", str(FIXTURES), "--notebooks", "99", "--reports-dir", str(tmp_path)]
    status = study.main(argv)
    assert status == 2
    assert "no notebook called '99'" in capsys.readouterr().err


def test_a_heldout_content_study_publishes_beside_the_headline_not_over_it():
    from motion_transition.study.profiles import notebook_parameters

    assert study.report_folder({"dataset": "bandai-namco-2"}) == "bandai-namco-2"
    assert study.report_folder({"dataset": "bandai-namco-2", "split": "standard"}) == "bandai-namco-2"
    assert study.report_folder({"dataset": "bandai-namco-2", "split": "heldout-content"}) == "bandai-namco-2-heldout-content"
    full = {name: notebook_parameters("full", name) for name in ("01_manifold", "02_sampler", "03_evaluation")}
    held = {name: notebook_parameters("heldout", name) for name in full}
    assert all(p["split"] == "heldout-content" for p in held.values())
    # Nothing the held-out study writes or reads is a path of the headline study.
    for name in full:
        for key in ("run_dir", "release_checkpoint", "manifold_checkpoint", "sampler_checkpoint"):
            if key in full[name]:
                assert held[name][key] != full[name][key] and "heldout-content" in held[name][key], (name, key)


def test_tiny_budgets_are_iterations_not_minutes():
    # A wall-clock stop on a busy machine would cut a stage and still report "ok".
    from motion_transition.study.profiles import notebook_parameters

    for notebook in ("01_manifold", "02_sampler"):
        params = notebook_parameters("tiny", notebook)
        declared = study_notebooks.declared_parameters(study_notebooks.convert_notebook(REPO / "notebooks" / f"{notebook}.py",
                                                                    Path(tempfile.mkdtemp())))
        assert "max_minutes" in declared
        assert params.get("max_minutes", None) == 0.0, notebook


def test_the_readme_form_of_a_json_parameter_through_make_keeps_its_quotes():
    import re
    import shlex

    readme = (REPO / "docs" / "usage.md").read_text()
    documented = re.search(r'`make study ARGS="(--notebooks 04[^`]*)"`', readme).group(1)
    args = documented.replace('\\"', '"')  # as the shell hands it to make inside double quotes
    dry = subprocess.run(["make", "-n", "study", f"ARGS={args}"], cwd=REPO, capture_output=True, text=True, timeout=60)
    command = next(line for line in dry.stdout.splitlines() if "motion_transition.study" in line)
    words = shlex.split(command)
    value = words[words.index("-p") + 1]
    assert study.parse_override(value) == ("variants", ["paper-s0", "t_zero=10"])


def test_a_sweep_variant_runs_in_a_spawned_process_and_reports_back(tmp_path):
    # Sweeps train two variants at once, each notebook in a process of its own (papermill
    # changes the working directory of its whole process while it runs).
    from motion_transition.study import sweeps

    paths = study.StudyPaths.default(notebooks_dir=FIXTURES, reports_dir=tmp_path / "reports",
                                     build_dir=tmp_path / "build")
    data_dir = tmp_path / "reports" / "synthetic" / "00_hello_data"
    parameters = {"dataset": "synthetic", "data_path": "", "greeting": "from a child",
                  "output_dir": paths.for_notebook(data_dir)}
    result = sweeps.run_in_a_process(FIXTURES / "00_hello.py", parameters, paths, "tiny", None)
    assert result.ok and result.html == tmp_path / "reports" / "synthetic" / "00_hello.html"
    assert json.loads((data_dir / "hello.json").read_text())["greeting"] == "from a child"
    failed = sweeps.run_in_a_process(FIXTURES / "00_hello.py", {**parameters, "fail": True}, paths, "tiny", None)
    assert not failed.ok and "asked to fail" in failed.message()


def test_the_index_links_the_sweeps_and_experiments_below_it(tmp_path):
    dataset_dir = tmp_path / "bandai-namco-2"
    for page in ("ablations/z_target/index.html", "ablations/z_dt/index.html", "ablations/z_dt/paper-s0.html",
                 "experiments/stage2-lr-low/01_manifold.html"):
        (dataset_dir / page).parent.mkdir(parents=True, exist_ok=True)
        (dataset_dir / page).write_text("<html></html>")
    result = study.NotebookResult("02_sampler", "ok", 1.0, "2026-12-18T00:00:00+00:00", "full", {},
                                  html=dataset_dir / "02_sampler.html", data_dir=dataset_dir / "02_sampler_data")
    study_reports.update_index(dataset_dir, "bandai-namco-2", result)
    page = (dataset_dir / "index.html").read_text()
    links = ["ablations/z_dt/index.html", "ablations/z_target/index.html", "experiments/stage2-lr-low/01_manifold.html"]
    assert all(f'href="{link}"' in page for link in links)
    assert "paper-s0.html" not in page  # a variant is reached through its sweep's index
    assert study_reports.further_reports(dataset_dir) == links


def test_a_build_folder_linked_from_elsewhere_keeps_its_path_under_the_root(tmp_path):
    root, elsewhere = tmp_path / "repo", tmp_path / "big-disk" / "build"
    elsewhere.mkdir(parents=True)
    root.mkdir()
    (root / "build").symlink_to(elsewhere, target_is_directory=True)
    paths = study.StudyPaths.default(root=root)
    assert paths.for_notebook(root / "build" / "runs" / "x") == "build/runs/x"
    assert paths.for_notebook(root / "reports" / ".." / "build" / "y") == "build/y"
    assert paths.for_notebook(elsewhere / "z") == (elsewhere / "z").resolve().as_posix()  # outside: absolute
    assert paths.for_notebook(paths.build_dir / "staging") == "build/staging"


# --------------------------------------------------------------------------- checks before any work


@pytest.mark.parametrize("value, default, expected", [
    ("abc", 0, "an integer"),
    (1.5, 0, "an integer"),
    (True, 0, "an integer"),
    (3, 0, None),
    (3, 0.5, None),
    (True, 0.5, "a finite number"),
    (1, False, "true or false"),
    (3, "walk", "a string (quote digits to make them one: '\"12\"')"),
    ("3", "walk", None),
    ("x", [1, 2], "a list"),
    ([5, "x"], [5, 8], "a list of integers"),
    (["a"], [], None),
    ({"a": 1}, None, None),   # no literal default: any value
    ([1], {"a": 1}, "an object ({...})"),
])
def test_parameter_mismatch_follows_the_type_of_the_default(value, default, expected):
    assert study_notebooks.parameter_mismatch(value, default) == expected


def test_override_problems_name_the_parameter_the_value_and_the_notebooks():
    notebooks = [REPO / "notebooks" / "00_data.py", REPO / "notebooks" / "01_manifold.py"]
    problems = study.override_problems(notebooks, {"seed": "abc", "batch_size": 0, "lr": 1e-3, "dataset": "x",
                                                   "n_samples": 0})
    assert problems == ['parameter seed = "abc": expected an integer, the type of its default in 00_data, 01_manifold',
                        "parameter batch_size = 0: expected a positive number"]   # n_samples: 02's only


def test_a_bad_parameter_is_refused_before_any_notebook_runs(tmp_path, capsys):
    argv = ["--notebooks-dir", str(FIXTURES), "--reports-dir", str(tmp_path / "reports"),
            "--build-dir", str(tmp_path / "build"), "-p", "fail=3", "-p", "greeting=3"]
    assert study.main(argv) == 2
    assert capsys.readouterr().err.splitlines() == [
        "study: parameter fail = 3: expected true or false, the type of its default in 00_hello",
        "study: parameter greeting = 3: expected a string (quote digits to make them one: '\"12\"'), "
        "the type of its default in 00_hello",
    ]
    assert not (tmp_path / "reports").exists() and not (tmp_path / "build").exists()


@pytest.mark.parametrize("selection", ["", ",", " , "])
def test_an_empty_notebook_selection_is_refused_not_taken_for_all(tmp_path, capsys, selection):
    argv = ["--notebooks-dir", str(FIXTURES), "--notebooks", selection, "--reports-dir", str(tmp_path / "reports"),
            "--build-dir", str(tmp_path / "build")]
    assert study.main(argv) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"study: --notebooks {selection!r} names no notebook; give stems or numbers (00_data,01), "
        "or leave the option out to run them all"]
    assert not (tmp_path / "reports").exists()
    with pytest.raises(ValueError, match="empty"):
        study_notebooks.select_notebooks(study_notebooks.discover_notebooks(FIXTURES), [])


def test_a_kernel_that_dies_while_starting_is_started_again(tmp_path, monkeypatch, capsys):
    """Kernels started side by side can race for a port and die before any cell: the notebook
    is run again (no cell had run), up to KERNEL_START_ATTEMPTS times; any other error is not."""
    real = study.papermill.execute_notebook
    calls = []

    def flaky(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError(f"{study.KERNEL_DIED_AT_START}")
        return real(*args, **kwargs)

    monkeypatch.setattr(study.papermill, "execute_notebook", flaky)
    monkeypatch.setattr(study.time, "sleep", lambda seconds: None)
    paths = study.StudyPaths.default(notebooks_dir=FIXTURES, reports_dir=tmp_path / "reports", build_dir=tmp_path / "build")
    (result,) = study.run_study("tiny", names=["00"], paths=paths)
    assert result.ok and len(calls) == 2
    assert "its kernel died while starting" in capsys.readouterr().err

    def broken(*args, **kwargs):
        calls.append(1)
        raise RuntimeError("something else")

    calls.clear()
    monkeypatch.setattr(study.papermill, "execute_notebook", broken)
    (result,) = study.run_study("tiny", names=["00"], paths=paths)
    assert not result.ok and len(calls) == 1


def test_the_revision_is_dirty_for_changed_code_not_for_the_reports_runs_write(tmp_path):
    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "reports").mkdir()
    (tmp_path / "reports" / "index.html").write_text("old")
    (tmp_path / "code.py").write_text("x = 1\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "first")
    clean = study.git_revision(tmp_path)
    assert clean and not clean.endswith("-dirty")
    (tmp_path / "reports" / "index.html").write_text("a run published here")
    (tmp_path / "reports" / "new.html").write_text("and here")
    assert study.git_revision(tmp_path) == clean
    (tmp_path / "code.py").write_text("x = 2\n")
    assert study.git_revision(tmp_path) == clean + "-dirty"


def test_the_realtime_profile_is_the_released_recipe_at_lstm_512_in_its_own_reports_folder():
    from motion_transition.study.profiles import notebook_parameters
    from motion_transition.study.runner import report_folder
    from motion_transition.study.sweep_variants import scaled_sizes

    full, realtime = notebook_parameters("full", "02_sampler"), notebook_parameters("realtime", "02_sampler")
    assert {k: realtime[k] for k in scaled_sizes(512)} == scaled_sizes(512)
    # Nothing else of the recipe changes: the sizes, and where the run and its reports live.
    changed = {k for k in set(full) | set(realtime) if full.get(k) != realtime.get(k)}
    assert changed == {*scaled_sizes(512), "run_dir", "release_checkpoint", "committed_dir", "profile"}
    assert report_folder(realtime, "realtime") == "bandai-namco-2-realtime"
    assert report_folder(full, "full") == "bandai-namco-2"
    assert report_folder(full, "sweep-full") == "bandai-namco-2"   # the sweeps' label, no profile of the table
    scoring = notebook_parameters("realtime", "03_evaluation")
    assert scoring["sampler_checkpoint"] == realtime["release_checkpoint"] != full["release_checkpoint"]
