"""What the machine offers a training run: its processor, native bfloat16, CUDA, and a record of it.

Every report that states a speed or a training budget names the hardware it ran on with
:func:`hardware_record`, so the notebooks and benchmarks build that record in one place.

bfloat16 pays on a CPU only where the matrix units take it natively (Intel AMX or the
AVX512-BF16 instructions); elsewhere PyTorch emulates it, several hundred times slower than
float32 (measured 0.3 against 69 GFLOP/s on an AVX2 core), so ``precision="auto"`` chooses it
only where it is native.
"""

from __future__ import annotations

import contextlib
import os
import platform
from pathlib import Path

BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")


def _cpuinfo_field(*names: str) -> str | None:
    """The first ``/proc/cpuinfo`` value of any of ``names`` (None where the file or field is absent)."""
    path = Path("/proc/cpuinfo")
    if not path.exists():
        return None
    for line in path.read_text().splitlines():
        if line.startswith(names):
            return line.split(":", 1)[1].strip()
    return None


def cpu_flags() -> set[str]:
    """The processor's feature flags (``/proc/cpuinfo``; empty where the file is absent)."""
    return set((_cpuinfo_field("flags", "Features") or "").split())


def cpu_name() -> str:
    """The processor's model name, as the operating system gives it."""
    return _cpuinfo_field("model name") or platform.processor() or platform.machine()


def last_level_cache() -> str | None:
    """The processor's largest cache as the kernel lists it, e.g. ``"32 MiB L3"`` (None where
    ``/sys`` does not say): two hosts of one model name (a cloud's "AMD EPYC") can differ in it,
    and with it in how fast a frame's weights are read."""
    caches = []
    for index in sorted(Path("/sys/devices/system/cpu/cpu0/cache").glob("index*")):
        try:
            level = int((index / "level").read_text())
            size = (index / "size").read_text().strip()
        except (OSError, ValueError):
            continue
        if size.endswith("K") and size[:-1].isdigit():
            kib = int(size[:-1])
            caches.append((level, f"{kib // 1024} MiB" if kib % 1024 == 0 else f"{kib} KiB"))
    return f"{max(caches)[1]} L{max(caches)[0]}" if caches else None


def cpu_bf16_native() -> bool:
    """True when the CPU multiplies bfloat16 matrices in hardware (AMX or AVX512-BF16)."""
    return bool(cpu_flags() & set(BF16_CPU_FLAGS))


def resolve_device(device: str = "auto"):
    """``"auto"`` is CUDA when a GPU is visible, else the CPU; any other name is taken as given."""
    import torch

    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    resolved = torch.device(device)
    if resolved.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError(f"device {device!r} was asked for, but torch sees no CUDA device")
    return resolved


def resolve_precision(precision: str, device) -> str:
    """``"float32"`` or ``"bfloat16"`` for the matrix products of a run on ``device``.

    ``"auto"``: bfloat16 on a CUDA device that supports it and on a CPU with native bfloat16,
    float32 elsewhere. An explicit ``"bfloat16"`` is honoured even where it is emulated.
    """
    import torch

    if precision not in ("auto", "float32", "bfloat16"):
        raise ValueError(f"precision must be 'auto', 'float32' or 'bfloat16', not {precision!r}")
    if precision != "auto":
        return precision
    if torch.device(device).type == "cuda":
        return "bfloat16" if torch.cuda.is_bf16_supported() else "float32"
    return "bfloat16" if cpu_bf16_native() else "float32"


def hardware_record(device=None) -> dict:
    """Processor, core count, torch threads, versions, bf16 and CUDA: what a report states."""
    import torch

    record = {
        "processor": cpu_name(),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "cache": last_level_cache(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "bf16_native": cpu_bf16_native(),
        "cuda": torch.cuda.is_available(),
    }
    if torch.cuda.is_available():
        record["gpu"] = torch.cuda.get_device_name(0)
    if device is not None:
        record["device"] = str(device)
    return record


def init_distributed(device: str = "auto") -> tuple[int, int]:
    """(rank, world size): joins the process group that ``torchrun`` describes in the
    environment (NCCL when the run is on CUDA, gloo otherwise); (0, 1) without one."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1
    backend = "nccl" if resolve_device(device).type == "cuda" else "gloo"
    dist.init_process_group(backend=backend)
    return dist.get_rank(), dist.get_world_size()


@contextlib.contextmanager
def torch_threads(threads: int | None):
    """Run the block with ``threads`` torch intra-op threads (None or 0: as they are), then
    restore the previous count. CPU kernels may split a product differently with another
    thread count, and a long free-running rollout grows those last-bit differences; so an
    evaluation that should give the same figures in every notebook fixes its count."""
    import torch

    previous = torch.get_num_threads()
    if threads:
        torch.set_num_threads(int(threads))
    try:
        yield
    finally:
        torch.set_num_threads(previous)
