"""What CPU this process runs on: the model name and the instruction-set flags that decide which fast paths
(oneDNN kernels, native bfloat16) exist here. Read from ``/proc/cpuinfo`` (Linux); elsewhere the flags are empty."""
from __future__ import annotations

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
