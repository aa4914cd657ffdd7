"""The repository root, the working directory every notebook and profile path is relative to,
and the build folder under it where runs, caches, the synthetic set and scratch go."""

from __future__ import annotations

import os
from pathlib import Path


def _find_root() -> Path:
    """Above the package in a source checkout (where ``pyproject.toml`` is), else the cwd."""
    here = Path(__file__).resolve().parents[3]
    if (here / "pyproject.toml").is_file():
        return here
    return Path.cwd()


ROOT = _find_root()


def enter_root() -> Path:
    """Make the repository root the working directory (Jupyter starts a notebook's kernel in
    ``notebooks/``; papermill, through the study runner, already starts it in the root)."""
    os.chdir(ROOT)
    return ROOT


# Tests (and anyone keeping two studies apart) point the whole study at another build folder;
# the study runner passes it on to the notebook kernels through the environment.
BUILD_DIR_ENV = "MOTION_TRANSITION_BUILD_DIR"


def build_dir() -> str:
    """The build folder: ``$MOTION_TRANSITION_BUILD_DIR`` when set, else ``build`` (relative
    to the repository root)."""
    return os.environ.get(BUILD_DIR_ENV) or "build"
