"""Tests of what keeps a study run safe when it is stopped or raced (issue 31, item 12): Ctrl-C
and SIGTERM take one clean path (scratch removed, nothing published, one line, 130 or 143), and
two processes swapping one published folder take turns; and of the runner's parameter schema
following the training configuration's (item 10).

The signal tests run the fixture notebook 00_hello in a kernel, told to wait for a file that
never comes, and stop the runner while its cell waits.
"""

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from motion_transition.study import profiles
from motion_transition.study import runner as study
from motion_transition.study.notebooks import parameter_defaults
from motion_transition.util import atomic

FIXTURES = Path(__file__).parent / "fixtures" / "notebooks"
REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- signals


def _start_a_waiting_run(tmp_path):
    """A study run of 00_hello whose cell waits; returns the process once the cell has staged its data."""
    command = [sys.executable, "-m", "motion_transition.study", "--notebooks-dir", str(FIXTURES),
               "--reports-dir", str(tmp_path / "reports"), "--build-dir", str(tmp_path / "build"),
               "--notebooks", "00_hello", "-p", f"wait_for={tmp_path / 'never'}"]
    # SIGINT as a terminal's Ctrl-C finds it: a child of a background job inherits it ignored.
    run = subprocess.Popen(command, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while not list((tmp_path / "build" / "staging").glob("*/00_hello_data/hello.json")):
        assert run.poll() is None and time.monotonic() < deadline, run.communicate()
        time.sleep(0.1)
    return run


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_a_study_run_cleanly(tmp_path, signum, status):
    run = _start_a_waiting_run(tmp_path)
    try:
        run.send_signal(signum)
        out, err = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == status, err[-2000:]
    # No traceback of the runner's (the kernel's own log, on stderr too, is ipykernel's affair).
    assert "motion_transition/study/" not in err and "never retrieved" not in err, err[-2000:]
    assert "Traceback" not in out
    name = signal.Signals(signum).name
    message = [line for line in err.splitlines() if line.startswith("study:")]
    assert message == [f"study: interrupted by {name} while 00_hello ran: its scratch folder removed, "
                       "nothing of it published"], err
    assert out.splitlines()[-1] == "[1/1] 00_hello ... interrupted"
    assert not list((tmp_path / "build" / "staging").iterdir())   # the run's scratch folder is gone
    assert not (tmp_path / "reports").exists()                    # nothing published, no index row
    assert not (tmp_path / "build" / "failed").exists()           # an interruption is not a failure


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_a_signal_while_a_report_is_published_waits_for_the_end_of_it():
    before, finished = signal.getsignal(signal.SIGTERM), False
    with study.INTERRUPTIONS.handled():
        with pytest.raises(study.Interrupted) as stopped:
            with study.INTERRUPTIONS.deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)   # the handler runs here, and must not raise
                finished = True
        assert finished and stopped.value.signum == signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) == before   # the previous handler is back


# --------------------------------------------------------------------------- swapping a folder

_SWAPPER = """
import json, sys, time
from pathlib import Path
from motion_transition.util import atomic

published, work, tag, rounds, go = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3], int(sys.argv[4]), Path(sys.argv[5])
parts = ["a.json", "b.csv", "c.txt"]
errors, incomplete = [], 0
while not go.exists():   # both swappers start together
    time.sleep(0.005)
for i in range(rounds):
    staging = work / f"{tag}-{i}"
    staging.mkdir()
    for part in parts:
        (staging / part).write_text(f"{tag}-{i}")
    try:
        atomic.swap_in_folder(staging, published)
    except Exception as error:
        errors.append(f"{type(error).__name__}: {error}")
    try:   # between two swaps the folder is there and whole: the files of one swap
        with atomic.exclusive(atomic.swap_lock_path(published)):
            contents = {path.name: path.read_text() for path in published.iterdir()}
        incomplete += sorted(contents) != parts or len(set(contents.values())) != 1
    except OSError:
        incomplete += 1
print(json.dumps({"errors": len(errors), "first_errors": errors[:3], "incomplete": incomplete}))
"""


def test_two_processes_swapping_one_folder_take_turns(tmp_path):
    published, go = tmp_path / "reports" / "00_data_data", tmp_path / "go"
    rounds = 300   # 600 swaps: the unlocked swap failed in 86 of them
    swappers = []
    for tag in ("first", "second"):
        work = tmp_path / f"staging-{tag}"
        work.mkdir()
        swappers.append(subprocess.Popen([sys.executable, "-c", _SWAPPER, str(published), str(work), tag,
                                          str(rounds), str(go)], stdout=subprocess.PIPE, text=True))
    go.touch()
    outcomes = [json.loads(swapper.communicate(timeout=300)[0]) for swapper in swappers]
    assert all(swapper.returncode == 0 for swapper in swappers)
    assert outcomes == [{"errors": 0, "first_errors": [], "incomplete": 0}] * 2, outcomes
    contents = {path.name: path.read_text() for path in published.iterdir()}
    assert sorted(contents) == ["a.json", "b.csv", "c.txt"] and len(set(contents.values())) == 1
    # No displaced folder is left behind; only the lock file stays (git ignores *.tmp).
    assert sorted(path.name for path in published.parent.iterdir()) == [atomic.swap_lock_path(published).name,
                                                                       published.name]
    assert [list((tmp_path / f"staging-{tag}").iterdir()) for tag in ("first", "second")] == [[], []]


def test_a_failed_swap_leaves_the_old_folder_published(tmp_path, monkeypatch):
    published, staging = tmp_path / "data", tmp_path / "staging"
    published.mkdir()
    (published / "old.txt").write_text("old")
    staging.mkdir()
    (staging / "new.txt").write_text("new")
    real_replace, calls = os.replace, []

    def second_rename_fails(source, target):
        calls.append(target)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real_replace(source, target)

    monkeypatch.setattr(atomic.os, "replace", second_rename_fails)
    with pytest.raises(OSError, match="No space"):
        atomic.swap_in_folder(staging, published)
    monkeypatch.setattr(atomic.os, "replace", real_replace)
    assert [path.name for path in published.iterdir()] == ["old.txt"]
    assert (staging / "new.txt").read_text() == "new"   # the new data is kept for another try
    assert sorted(path.name for path in tmp_path.iterdir()) == sorted(
        [atomic.swap_lock_path(published).name, "data", "staging"])


@pytest.mark.skipif(not os.access("/dev/shm", os.W_OK), reason="needs a second file system at /dev/shm")
def test_a_swap_from_another_file_system_copies_the_folder_beside_the_published_one(tmp_path):
    if os.stat("/dev/shm").st_dev == os.stat(tmp_path).st_dev:
        pytest.skip("/dev/shm is on the file system of the test's folder")
    staging = Path(tempfile.mkdtemp(dir="/dev/shm", prefix="swap-test-"))
    try:
        (staging / "new.txt").write_text("new")
        published = tmp_path / "data"
        atomic.swap_in_folder(staging, published)
        assert (published / "new.txt").read_text() == "new" and not staging.exists()
    finally:
        if staging.exists():
            for path in staging.iterdir():
                path.unlink()
            staging.rmdir()


# --------------------------------------------------------------------------- the runner's schema


def test_the_runners_ranges_cover_the_training_configurations():
    from motion_transition.training.config import NON_NEGATIVE_FIELDS, POSITIVE_FIELDS, POSITIVE_MODEL_FIELDS

    declared = set()
    for py_path in sorted((REPO / "notebooks").glob("[0-9][0-9]_*.py")):
        declared |= set(parameter_defaults(py_path))
    assert (POSITIVE_FIELDS | POSITIVE_MODEL_FIELDS) & declared <= profiles.POSITIVE_PARAMETERS
    assert NON_NEGATIVE_FIELDS & declared <= profiles.NON_NEGATIVE_PARAMETERS
    assert not profiles.POSITIVE_PARAMETERS & profiles.NON_NEGATIVE_PARAMETERS
