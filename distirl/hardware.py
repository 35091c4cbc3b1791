"""What CPU this process runs on: the model name and the instruction-set flags that decide which fast paths
(oneDNN kernels, native bfloat16) exist here. Read from ``/proc/cpuinfo`` (Linux); elsewhere the flags are empty."""
from __future__ import annotations

import ctypes
import functools
import platform
from pathlib import Path

CPU_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16")
"""The flags recorded in ``summary.json``: AVX2, AVX-512, AVX-512 bfloat16 and the AMX tiles with bfloat16."""


def parse_cpuinfo(text: str) -> dict[str, object]:
    """``{"model": name, "flags": {flag: bool}}`` of the first processor in a ``/proc/cpuinfo`` text."""
    model, flags = "", set()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and not model:
            model = value.strip()
        elif key == "flags" and not flags:
            flags = set(value.split())
    return {"model": model or platform.processor() or platform.machine(),
            "flags": {f: f in flags for f in CPU_FLAGS}}


@functools.cache
def cpu_info() -> dict[str, object]:
    """This machine's CPU model and :data:`CPU_FLAGS` (read once)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        text = ""
    return parse_cpuinfo(text)


def native_bfloat16() -> bool:
    """Whether the CPU has bfloat16 arithmetic (AVX-512 BF16 or AMX BF16); without it bfloat16 is emulated."""
    flags = cpu_info()["flags"]
    return bool(flags["avx512_bf16"] or flags["amx_bf16"])  # type: ignore[index]


M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
"""glibc's ``mallopt`` parameter codes (``malloc.h``)."""
MMAP_THRESHOLD = 64 << 20
"""Allocations below this come from the heap once :func:`keep_heap` has run (glibc's default starts at 128 KiB)."""
TRIM_THRESHOLD = 128 << 20
"""Free memory at the top of the heap kept for reuse, not given back to the system, once :func:`keep_heap` ran."""


@functools.cache
def keep_heap() -> bool:
    """Make glibc's allocator keep freed memory for reuse (``mallopt``: :data:`MMAP_THRESHOLD`,
    :data:`TRIM_THRESHOLD`), once per process; True where it took effect, False elsewhere (another C library).

    A learner's update allocates and frees tensors of a few MiB per minibatch; with glibc's defaults many of them are
    mapped and unmapped each time, or the heap top is trimmed and grown again, so every update faults tens of
    thousands of fresh pages in (a cluster-sized GAIL batch: 20,000-70,000 page faults and 10-20 % of its time). The
    process then holds up to its peak heap plus :data:`TRIM_THRESHOLD` free."""
    try:
        libc = ctypes.CDLL(None)
        mallopt, _ = libc.mallopt, libc.gnu_get_libc_version     # glibc only: other C libraries use other codes
    except (OSError, AttributeError):
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1 and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1)
