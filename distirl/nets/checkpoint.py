"""Checkpoint bytes that load without running code: ``torch.save`` of plain containers, tensors and numbers,
read back with ``torch.load(weights_only=True)`` onto the CPU (a checkpoint of a GPU learner loads anywhere; the
learner then moves it to its device). Numpy arrays travel as tagged tensors and come back as arrays."""
from __future__ import annotations

import io
from typing import Any

import numpy as np
import torch

_ARRAY = "__ndarray__"


def _pack(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return {_ARRAY: torch.from_numpy(np.array(obj, order="C", copy=True))}   # keeps 0-d arrays 0-d
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {k: _pack(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_pack(v) for v in obj)
    return obj


def _unpack(obj: Any) -> Any:
    if isinstance(obj, dict):
        if set(obj) == {_ARRAY}:
            return obj[_ARRAY].numpy()
        return {k: _unpack(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_unpack(v) for v in obj)
    return obj


def checkpoint_bytes(tree: Any) -> bytes:
    """Serialise a tree of dicts, lists, tuples, numbers, strings, tensors and numpy arrays."""
    buf = io.BytesIO()
    torch.save(_pack(tree), buf)
    return buf.getvalue()


def load_checkpoint(data: bytes, source: str = "checkpoint") -> Any:
    """The tree :func:`checkpoint_bytes` wrote; a ValueError naming ``source`` when the bytes are truncated,
    corrupt or hold anything but plain data (no code runs while loading)."""
    try:
        return _unpack(torch.load(io.BytesIO(data), map_location="cpu", weights_only=True))
    except Exception as exc:  # torch raises several types on truncated or foreign files
        raise ValueError(f"{source}: not a readable distirl checkpoint ({type(exc).__name__}: {str(exc)[:200]})") \
            from None
