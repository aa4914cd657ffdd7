"""Fixtures shared by the tests that train toy networks."""

import subprocess
import sys

import pytest
import torch

from motion_transition.data.datasets import load_motion_data
from motion_transition.data.synthetic import generate_synthetic


@pytest.fixture(autouse=True)
def _one_thread():
    """Toy networks gain nothing from threads, and the tests may share the CPU."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """A small synthetic data set (5 clips of 200 frames), built once per test module."""
    base = tmp_path_factory.mktemp("synthetic")
    generate_synthetic(base / "set", clips_per_subject=1, frames_per_clip=200)
    return load_motion_data("synthetic", base / "set", cache_dir=base / "cache")


_HOLD_LOCK = """
import fcntl, sys, time
handle = open(sys.argv[1], "a")
fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
print("held", flush=True)
time.sleep(120)
"""


@pytest.fixture
def hold_lock():
    """``hold_lock(path)``: another process takes an exclusive ``flock`` on ``path`` and keeps it
    until the test ends (POSIX only)."""
    if sys.platform == "win32":
        pytest.skip("flock is POSIX")
    holders = []

    def hold(path):
        holder = subprocess.Popen([sys.executable, "-c", _HOLD_LOCK, str(path)], stdout=subprocess.PIPE, text=True)
        holders.append(holder)
        assert holder.stdout.readline().strip() == "held"
        return holder

    yield hold
    for holder in holders:
        holder.kill()
        holder.wait()
