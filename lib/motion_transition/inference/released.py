"""Which released sampler a command uses when none is named.

Two samplers are released per data set (``checkpoints/<dataset>/``): ``sampler.pt``, the
reproduction at the paper's sizes (LSTM 1024), and ``realtime/sampler.pt``, the real-time
default (LSTM 512, encoders 256 -> 128, ``z_dt`` of 128 dims; the same recipe), which reads
about a quarter of the weights a frame. The real-time one is the default of the generator and
the real-time path where it is released; the reproduction where it is not."""

from __future__ import annotations

from pathlib import Path

from motion_transition.util.repository import ROOT

REALTIME = "checkpoints/{dataset}/realtime/sampler.pt"
REPRODUCTION = "checkpoints/{dataset}/sampler.pt"


def default_sampler(dataset: str = "bandai-namco-2", root=None) -> Path:
    """The released sampler a command uses when given none: the real-time pair when released,
    else the paper-size reproduction. Raises FileNotFoundError naming both places when neither
    is there. ``root``: the repository root (default: this checkout's)."""
    base = Path(ROOT if root is None else root)
    candidates = [base / REALTIME.format(dataset=dataset), base / REPRODUCTION.format(dataset=dataset)]
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(f"no released sampler of {dataset}: neither {candidates[0]} nor {candidates[1]} "
                            f"exists (pass --checkpoint PATH, or train one: make study)")
