"""Fixtures shared by the tests that train toy networks."""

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
