"""Run the study's notebooks and publish their reports.

The notebooks live in ``notebooks/`` as jupytext percent scripts ``NN_name.py``: those are
the reviewed source, each paired with an output-free ``NN_name.ipynb`` (see
``notebooks/jupytext.toml``). A run, for each notebook in name order:

1. converts the ``.py`` to a notebook in ``build/notebooks/``;
2. keeps the profile's parameters (:mod:`motion_transition.study.profiles`) plus the command-line
   overrides that the notebook's ``parameters`` cell declares, and warns about the rest (the
   overrides are checked before the first notebook runs: each must have the type of the cell's
   default and be in the range :mod:`~motion_transition.study.profiles` declares);
3. executes it with papermill in the repository root, with ``output_dir`` set to
   ``reports/<dataset>/<name>_data/`` for the data behind its figures (CSV/JSON);
4. on success writes ``reports/<dataset>/<name>.html`` (the executed notebook itself goes to
   ``build/executed/<dataset>/<name>.ipynb``, to open in Jupyter, and is not committed); on a failing
   cell keeps the executed notebook in ``build/failed/<name>.ipynb`` instead, so that the
   reports never hold a traceback, and stops (later notebooks build on earlier ones);
5. records the outcome in ``reports/<dataset>/index.json`` and ``index.html``, merged with
   the rows earlier runs left (a failure leaves the published row as it was and is recorded
   beside it, as its ``last_failure``).

Ctrl-C or SIGTERM stops a run on one clean path: the running notebook's scratch folder
(``build/staging/``) is removed, nothing of it is published, one line says so, and the exit
status is 130 or 143. A report already being published is finished first.

Command line::

    python -m motion_transition.study [--profile tiny|full] [--dataset NAME] [--data PATH]
        [--notebooks 00_data,01_manifold] [-p key=value ...] [--reports-dir reports]
        [--notebooks-dir notebooks] [--build-dir build] [--sync]

``--sync`` only regenerates every ``notebooks/NN_name.ipynb`` from its ``.py``;
:func:`~motion_transition.study.notebooks.check_pairing` lists the pairs that need it.
"""

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import nbformat
import papermill
from papermill.exceptions import PapermillExecutionError

from motion_transition.study.notebooks import (ERROR_MARKER_TAG, INJECTED_TAG, KERNEL_ARGUMENTS, KERNEL_NAME,
                                               NOTEBOOK_GLOB, check_kernel, convert_notebook, declared_parameters,
                                               discover_notebooks, select_notebooks, split_parameters, sync_notebooks)
from motion_transition.study.interrupts import INTERRUPTIONS, Interrupted, StudyKernelManager
from motion_transition.study.profiles import DEFAULT_PROFILE, PROFILES, notebook_parameters, profile_names
from motion_transition.study.overrides import ParameterError, override_problems, parse_override
from motion_transition.study.reports import now_utc, publish, update_index
from motion_transition.util import atomic, repository
from motion_transition.util import paths as paths_check
from motion_transition.util.repository import BUILD_DIR_ENV
from motion_transition.util.repository import build_dir as build_dir_setting

# Study notebooks are numbered; other .py files in notebooks/ (helpers) are not run.


REPO_ROOT = repository.ROOT
# jupyter_client's words for a kernel that exited before answering its first request.
KERNEL_DIED_AT_START = "Kernel died before replying to kernel_info"
KERNEL_START_ATTEMPTS = 3


# --------------------------------------------------------------------------- paths and results


@dataclass
class StudyPaths:
    """Where a run reads its notebooks and writes its products."""

    root: Path
    notebooks_dir: Path
    reports_dir: Path
    build_dir: Path

    @classmethod
    def default(cls, root=None, notebooks_dir=None, reports_dir=None, build_dir=None):
        """Paths under ``root`` (the repository root) for any folder not given."""
        root = Path(root or REPO_ROOT).resolve()
        return cls(
            root=root,
            notebooks_dir=Path(notebooks_dir or root / "notebooks").resolve(),
            reports_dir=Path(reports_dir or root / "reports").resolve(),
            # not resolved: a build folder linked from another disk stays under the root
            build_dir=Path(os.path.normpath(Path(build_dir or root / build_dir_setting()).absolute())),
        )

    def dataset_dir(self, dataset):
        """``reports/<dataset>/``, refusing names that would escape the reports folder."""
        if not isinstance(dataset, str) or not dataset or "/" in dataset or "\\" in dataset or dataset.startswith("."):
            raise ValueError(f"dataset name {dataset!r} cannot name a reports folder")
        return self.reports_dir / dataset

    def for_notebook(self, path):
        """``path`` as a notebook should see it: relative to the root when inside it.

        Relative paths keep machine-specific prefixes out of the published reports. A folder
        inside the root that is a symbolic link (a build folder on another disk) keeps its path
        under the root: the path is tried as written before its links are resolved.
        """
        written = Path(os.path.normpath(Path(path).absolute()))
        for candidate in (written, written.resolve()):
            try:
                return candidate.relative_to(self.root).as_posix()
            except ValueError:
                continue
        return written.resolve().as_posix()


@dataclass
class CellFailure:
    """Where and how a notebook failed."""

    index: int | None  # 0-based, counting the cells of the source .py; None if unknown
    first_line: str
    ename: str
    evalue: str


@dataclass
class NotebookResult:
    """The outcome of running one notebook."""

    name: str
    status: str  # "ok" or "failed"
    wall_s: float
    date: str
    profile: str
    parameters: dict  # the ones passed to the notebook
    ignored: list = field(default_factory=list)
    html: Path | None = None
    ipynb: Path | None = None
    data_dir: Path | None = None
    failure: CellFailure | None = None
    failed_notebook: Path | None = None
    revision: str | None = None  # the code's git revision it ran at (git_revision)

    @property
    def ok(self):
        return self.status == "ok"

    def message(self):
        """The one-paragraph explanation of a failure, for the command line."""
        if self.failure is None:
            return f"notebook {self.name} ran fine"
        failure = self.failure
        if failure.index is None:
            where = "before or outside any cell"
        else:
            where = f"in cell {failure.index} (0-based; cell #{failure.index + 1} of {self.name}.py)"
            if failure.first_line:
                where += f", which starts: {failure.first_line}"
        lines = [f"notebook {self.name} failed {where}", f"  {failure.ename}: {failure.evalue}"]
        if self.failed_notebook is not None:
            lines.append(f"  executed notebook kept at {_shown(self.failed_notebook)}")
        return "\n".join(lines)


# --------------------------------------------------------------------------- small helpers


def _shown(path):
    """``path`` for a message: relative to the cwd when inside it."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def _warn(message):
    print(f"warning: {message}", file=sys.stderr, flush=True)


def _first_line(source):
    """The first non-blank line of a cell, shortened for a one-line message."""
    for line in source.splitlines():
        if line.strip():
            line = line.strip()
            return line if len(line) <= 100 else line[:97] + "..."
    return ""


def git_revision(root):
    """``git describe`` of the checkout's code, ``-dirty`` when a tracked file outside
    ``reports/`` differs from it (the reports are what runs write, so the study's own outputs
    never mark a report's code as changed); None outside git or before the first commit."""
    def git(*args):
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)

    try:
        described = git("describe", "--always", "--abbrev=12")
        changed = git("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)reports")
    except (OSError, subprocess.SubprocessError):
        return None
    if described.returncode != 0 or not described.stdout.strip():
        return None
    dirty = changed.returncode != 0 or bool(changed.stdout.strip())
    return described.stdout.strip() + ("-dirty" if dirty else "")


# --------------------------------------------------------------------------- failures


def _source_cells(nb):
    """``(source_index, cell)`` for the cells of an executed notebook that came from its .py."""
    index = 0
    for cell in nb.cells:
        tags = cell.get("metadata", {}).get("tags", [])
        if INJECTED_TAG in tags or ERROR_MARKER_TAG in tags:
            continue
        yield index, cell
        index += 1


def _error_output(cell):
    """The first error output of ``cell``, or None."""
    for output in cell.get("outputs", []):
        if output.get("output_type") == "error":
            return output
    return None


def locate_failure(nb, exception=None):
    """The :class:`CellFailure` of an executed notebook, or None if every cell succeeded.

    A cell failed if it holds an error output or papermill marked it failed. When the run
    raised without either (the kernel died, a cell timed out) the culprit is the last cell
    that started, since papermill marks even that one "completed".
    """
    last_started = None
    for index, cell in _source_cells(nb):
        state = cell.get("metadata", {}).get("papermill", {})
        error = _error_output(cell)
        if error is not None or state.get("status") == "failed" or state.get("exception"):
            ename = error.get("ename", "") if error else ""
            evalue = error.get("evalue", "") if error else ""
            return _failure(index, cell, exception, ename, evalue)
        if state.get("start_time"):
            last_started = (index, cell)
    if exception is None:
        return None
    if last_started is not None:
        return _failure(*last_started, exception, "", "")
    return CellFailure(None, "", type(exception).__name__, _exception_text(exception))


def _failure(index, cell, exception, ename, evalue):
    """A :class:`CellFailure`, preferring what papermill's exception says about the error."""
    if isinstance(exception, PapermillExecutionError):
        ename, evalue = exception.ename, exception.evalue
    elif exception is not None and not ename:
        ename, evalue = type(exception).__name__, _exception_text(exception)
    return CellFailure(index, _first_line(cell.get("source", "")), ename or "Error", evalue)


def _exception_text(exception):
    """The first line of an exception's message (runner errors can be long)."""
    text = str(exception).strip()
    return text.splitlines()[0] if text else ""


# --------------------------------------------------------------------------- running


def run_notebook(py_path, parameters, paths, profile=DEFAULT_PROFILE, label=None):
    """Run one notebook with ``parameters`` (``output_dir`` included) and publish it.

    Returns a :class:`NotebookResult`; a failure is reported in it, not raised, with the
    executed notebook in ``build/failed/``. ``parameters["dataset"]`` picks the reports folder.
    With a ``label``, prints one progress line: the label, then the outcome and wall time.
    An interruption (Ctrl-C, or SIGTERM under :func:`main`) removes the run's scratch folder
    and propagates; the published reports stay as they were.
    """
    name = Path(py_path).stem
    # This run's own scratch folder (executed notebook, staged data): two runs of one notebook
    # at once, into different reports folders, must not share (or delete) each other's.
    (paths.build_dir / "staging").mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f"{report_folder(parameters, profile)}-{name}-", dir=paths.build_dir / "staging"))
    progress = _Progress(label)
    try:
        return _run_in_scratch(py_path, parameters, paths, profile, scratch, progress)
    except KeyboardInterrupt:
        progress.interrupted()
        raise
    finally:
        with INTERRUPTIONS.deferred():  # a second Ctrl-C waits for the clean-up
            shutil.rmtree(scratch, ignore_errors=True)


def _run_in_scratch(py_path, parameters, paths, profile, scratch, progress):
    """:func:`run_notebook` with its scratch folder made: execute, then publish or keep the failure."""
    name = Path(py_path).stem
    dataset_dir = paths.dataset_dir(report_folder(parameters, profile))
    executed, staging = scratch / f"{name}.ipynb", scratch / f"{name}_data"
    start = time.monotonic()
    result = NotebookResult(name, "failed", 0.0, now_utc(), profile, {}, data_dir=dataset_dir / f"{name}_data")
    try:
        _execute(py_path, parameters, paths, result, executed, staging, progress)
        exception = None
    except Exception as error:  # any failure of the run is reported the same way
        exception = error
    INTERRUPTIONS.raise_pending()  # an interrupted run is neither published nor kept as a failure
    result.wall_s = time.monotonic() - start

    nb = nbformat.read(executed, as_version=4) if executed.exists() else None
    # A cell tagged raises-exception lets papermill go on, but its traceback must not be
    # published either, hence the check of a "successful" notebook too.
    result.failure = locate_failure(nb, exception) if nb is not None else None
    if result.failure is None and exception is not None:
        result.failure = CellFailure(None, "", type(exception).__name__, _exception_text(exception))
    # Once begun, keeping a failure or publishing a report finishes before an interruption
    # stops the run: a report is never half-published.
    with INTERRUPTIONS.deferred():
        if result.failure is not None:
            _keep_failure(result, nb, executed, staging, paths)
        else:
            _publish_success(result, nb, staging, dataset_dir, paths)
    progress.finish(result)
    return result


def _execute(py_path, parameters, paths, result, executed, staging, progress):
    """Execute the notebook into ``executed``, its data into ``staging``; fills in the
    parameters ``result`` passed and ignored. Raises what the execution raised."""
    name = Path(py_path).stem
    source = convert_notebook(py_path, paths.build_dir)
    declared = declared_parameters(source)
    if "reports_dir" in declared:  # the sweeps publish their variants beside this run's reports
        parameters = {**parameters, "reports_dir": paths.for_notebook(paths.reports_dir)}
    result.parameters, result.ignored = split_parameters(parameters, declared)
    if result.ignored:
        _warn(f"{name} does not declare, and so ignores: {', '.join(result.ignored)}")
    # The notebook writes its data into a staging folder, swapped in only if it succeeds: a
    # failed run leaves the published data as it was.
    run_parameters = dict(result.parameters)
    if "output_dir" in result.parameters:
        staging.mkdir()
        run_parameters["output_dir"] = paths.for_notebook(staging)
    progress.start()  # after the warnings, which would otherwise split the line
    for attempt in range(KERNEL_START_ATTEMPTS):
        try:
            with INTERRUPTIONS.watching():
                papermill.execute_notebook(
                    str(source),
                    str(executed),
                    parameters=run_parameters,
                    kernel_name=KERNEL_NAME,
                    language="python",
                    cwd=str(paths.root),
                    progress_bar=False,
                    extra_arguments=KERNEL_ARGUMENTS,
                    kernel_manager_class=StudyKernelManager,
                    on_cell_start=INTERRUPTIONS.stop_before_cell,
                )
            return
        except RuntimeError as error:
            # A kernel is given ports that it binds only once it runs, so kernels started side
            # by side (a sweep's variants) can race for one ("Address already in use") and die
            # before any cell ran: nothing has happened yet, so it is started again.
            if KERNEL_DIED_AT_START not in str(error) or attempt == KERNEL_START_ATTEMPTS - 1:
                raise
            _warn(f"{name}: its kernel died while starting ({error}); starting another")
            time.sleep(1.0 + attempt)


def _keep_failure(result, nb, executed, staging, paths):
    """Move the executed notebook and the data of a failed run to ``build/failed/``, for a look."""
    failed_copy = paths.build_dir / "failed" / f"{result.name}.ipynb"
    failed_copy.parent.mkdir(parents=True, exist_ok=True)
    if nb is not None:
        os.replace(executed, failed_copy)
        result.failed_notebook = failed_copy
    if staging.exists():
        failed_data = failed_copy.parent / f"{result.name}_data"
        shutil.rmtree(failed_data, ignore_errors=True)
        os.replace(staging, failed_data)


def _publish_success(result, nb, staging, dataset_dir, paths):
    """Swap the staged data in, write the report, and drop what older runs left."""
    result.status = "ok"
    if "output_dir" in result.parameters:
        atomic.swap_in_folder(staging, paths.root / result.parameters["output_dir"])
    executed_dir = paths.build_dir / "executed" / dataset_dir.name
    result.revision = git_revision(paths.root)
    result.ipynb, result.html = publish(nb, result, dataset_dir, result.revision, executed_dir)
    (dataset_dir / f"{result.name}.ipynb").unlink(missing_ok=True)  # an executed copy of an older layout
    (paths.build_dir / "failed" / f"{result.name}.ipynb").unlink(missing_ok=True)  # an old failure would mislead


class _Progress:
    """The progress line of one notebook: its label when it starts, its outcome at the end."""

    def __init__(self, label):
        self.label = label
        self.started = False

    def start(self):
        if self.label:
            print(f"{self.label} ...", end="", flush=True)
        self.started = True

    def finish(self, result):
        self._end(f"{result.status} in {result.wall_s:.1f} s")

    def interrupted(self):
        self._end("interrupted")

    def _end(self, outcome):
        if self.label:
            opening = " " if self.started else f"{self.label} ... "
            print(f"{opening}{outcome}", flush=True)


def report_folder(parameters, profile=None) -> str:
    """The reports folder of a run: its data set, with the split appended when that is not the
    standard one (``bandai-namco-2-heldout-content``), so a held-out-content study never
    overwrites the headline reports, and then the ``profile``'s ``report_suffix`` where it has
    one (``bandai-namco-2-realtime``: another model on the same data)."""
    split = parameters.get("split", "standard")
    folder = parameters["dataset"] if split == "standard" else f"{parameters['dataset']}-{split}"
    # A profile of the runner's table may name one; a label the sweeps pass (``sweep-full``) names none.
    suffix = PROFILES.get(profile, {}).get("report_suffix", "") if profile else ""
    return f"{folder}-{suffix}" if suffix else folder


def run_study(profile=DEFAULT_PROFILE, names=None, overrides=None, paths=None):
    """Run the selected notebooks (all when ``names`` is None) in name order; stop at the first
    failure.

    ``overrides`` are command-line parameters, applied over the profile's
    (:func:`motion_transition.study.profiles.notebook_parameters`) and checked first, against
    the types of the selected notebooks' defaults (:func:`override_problems`: a
    :class:`ParameterError` before any notebook runs). The index of each data set is updated
    after every notebook. Returns the :class:`NotebookResult` of each notebook run; only the
    last can have failed.
    """
    paths = paths or StudyPaths.default()
    notebooks = select_notebooks(discover_notebooks(paths.notebooks_dir), names)
    if not notebooks:
        raise ValueError(f"no notebooks ({NOTEBOOK_GLOB}) in {paths.notebooks_dir}")
    problems = override_problems(notebooks, overrides or {})
    if problems:
        raise ParameterError(problems)
    check_kernel()

    results = []
    for number, py_path in enumerate(notebooks, start=1):
        name = py_path.stem
        parameters = notebook_parameters(profile, name, overrides)
        dataset_dir = paths.dataset_dir(report_folder(parameters, profile))
        parameters["output_dir"] = paths.for_notebook(dataset_dir / f"{name}_data")

        label = f"[{number}/{len(notebooks)}] {name}"
        try:
            result = run_notebook(py_path, parameters, paths, profile, label=label)
        except Interrupted as stop:
            stop.notebook = name
            raise
        with INTERRUPTIONS.deferred():  # the index follows the report just published
            update_index(dataset_dir, report_folder(parameters, profile), result)
        results.append(result)
        if not result.ok:
            skipped = [path.stem for path in notebooks[number:]]
            if skipped:
                print(f"not run, since they may depend on {name}: {', '.join(skipped)}", flush=True)
            break
    return results


# --------------------------------------------------------------------------- command line


def build_parser():
    """The command-line interface."""
    parser = argparse.ArgumentParser(
        prog="python -m motion_transition.study",
        description="Run the study's notebooks and publish their reports in reports/<dataset>/.",
    )
    add = parser.add_argument
    add("--profile", default=DEFAULT_PROFILE, choices=profile_names(), help="run profile (default: %(default)s)")
    add("--dataset", help="data set name, overriding the profile's")
    add("--data", metavar="PATH", help="data set location (data_path), relative to the repository root")
    add("--notebooks", metavar="NAMES", help="comma-separated notebooks to run, stems or numbers (00_data,01)")
    add(
        "-p", "--parameter", action="append", default=[], metavar="KEY=VALUE",
        help="notebook parameter; VALUE is JSON if it parses, else a string (repeatable)",
    )  # fmt: skip
    add("--notebooks-dir", type=Path, help="folder of the NN_name.py notebooks (default: notebooks/)")
    add("--reports-dir", type=Path, help="folder of the published reports (default: reports/)")
    add("--build-dir", type=Path, help="folder of runs, caches, the synthetic set and scratch "
                                       f"(default: ${BUILD_DIR_ENV} or build/)")
    add("--sync", action="store_true", help="only regenerate notebooks/*.ipynb from their .py, without outputs")
    return parser


def _overrides(args):
    """The command line's parameters: -p pairs, then --dataset and --data."""
    overrides = dict(parse_override(text) for text in args.parameter)
    if args.dataset is not None:
        overrides["dataset"] = args.dataset
    if args.data is not None:
        overrides["data_path"] = args.data
    return overrides


def notebook_names(text):
    """The names of ``--notebooks`` (None: the option was not given, so all); a ValueError when
    it names none (``""`` or ``","``), which must not silently mean the whole study."""
    if text is None:
        return None
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise ValueError(f"--notebooks {text!r} names no notebook; give stems or numbers (00_data,01), "
                         "or leave the option out to run them all")
    return names


def main(argv=None):
    """Entry point; returns the exit status (0 ok, 1 a notebook failed, 2 bad usage, 130 or 143
    interrupted by SIGINT or SIGTERM)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        paths_check.check_folder_options({"--build-dir": args.build_dir, "--reports-dir": args.reports_dir})
    except paths_check.PathProblem as err:
        print(f"study: {err}", file=sys.stderr)
        return 2
    if args.build_dir is not None:
        # Through the environment, the profiles' "{build}" paths and the notebooks' kernels
        # (and the sweeps they run) use the same folder.
        os.environ[BUILD_DIR_ENV] = str(args.build_dir.resolve())
    paths = StudyPaths.default(
        notebooks_dir=args.notebooks_dir, reports_dir=args.reports_dir, build_dir=args.build_dir
    )

    if args.sync:
        written = sync_notebooks(paths.notebooks_dir)
        for path in written:
            print(f"synced {_shown(path)}")
        in_step = len(discover_notebooks(paths.notebooks_dir)) - len(written)
        print(f"{len(written)} notebook(s) regenerated, {in_step} already in step")
        return 0

    try:
        with INTERRUPTIONS.handled():
            results = run_study(args.profile, notebook_names(args.notebooks), _overrides(args), paths)
    except ParameterError as error:
        for problem in error.problems:
            print(f"study: {problem}", file=sys.stderr)
        return 2
    except (KeyError, ValueError, RuntimeError) as error:
        print(f"study: {error.args[0] if error.args else error}", file=sys.stderr)
        return 2
    except Interrupted as stop:
        print(f"study: {stop.message()}", file=sys.stderr)
        return 128 + stop.signum
    except KeyboardInterrupt:  # outside the handlers' reach (say, before they were installed)
        print("study: interrupted", file=sys.stderr)
        return 128 + signal.SIGINT

    if results and not results[-1].ok:
        print(f"study: {results[-1].message()}", file=sys.stderr)
        return 1
    indexes = sorted({_shown(result.html.parent / "index.html") for result in results})
    print(f"all {len(results)} notebook(s) ok; index: {', '.join(indexes)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
