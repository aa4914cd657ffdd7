"""The repository root, the working directory every notebook and profile path is relative to."""

from __future__ import annotations

import os
from pathlib import Path


def _find_root() -> Path:
    """Above the package in a source checkout (where ``pyproject.toml`` is), else the cwd."""
    here = Path(__file__).resolve().parents[2]
    if (here / "pyproject.toml").is_file():
        return here
    return Path.cwd()


ROOT = _find_root()


def enter_root() -> Path:
    """Make the repository root the working directory (Jupyter starts a notebook's kernel in
    ``notebooks/``; papermill, through the study runner, already starts it in the root)."""
    os.chdir(ROOT)
    return ROOT
