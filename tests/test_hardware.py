"""The allocator setting of learner processes: on glibc a large array freed and allocated again reuses the memory
instead of faulting fresh pages in; where the C library is another, nothing changes and nothing fails."""
from __future__ import annotations

import ctypes
import json
import subprocess
import sys

import pytest

from distirl import hardware

CHILD = r"""
import json, resource, sys
import numpy as np
from distirl.hardware import keep_heap
applied = keep_heap() if sys.argv[1] == "keep" else False
faults = []
for _ in range(10):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    a = np.empty(40 << 18, np.float32)      # 40 MiB: above glibc's largest dynamic mmap threshold (32 MiB)
    a.fill(1.0)
    del a
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(json.dumps({"applied": applied, "faults": faults}))
"""


def _faults(mode: str) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, mode], capture_output=True, text=True, check=True, timeout=60)
    return json.loads(out.stdout.splitlines()[-1])


def test_a_freed_large_array_is_reused_without_page_faults():
    kept, default = _faults("keep"), _faults("default")
    if not kept["applied"]:
        pytest.skip("not glibc: keep_heap leaves the allocator as it is (the fallback is tested below)")
    first = kept["faults"][0]                                # the first array's pages (fewer with huge pages)
    assert first > 10 and min(default["faults"][1:]) >= first // 2    # glibc's default maps every one afresh
    assert max(kept["faults"][1:]) <= first // 20                     # kept: the first one's pages serve the rest


def test_without_glibc_keep_heap_does_nothing(monkeypatch):
    def no_libc(name):
        raise OSError("no C library here")

    hardware.keep_heap.cache_clear()
    monkeypatch.setattr(ctypes, "CDLL", no_libc)
    try:
        assert hardware.keep_heap() is False
    finally:
        hardware.keep_heap.cache_clear()
