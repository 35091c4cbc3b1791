"""Checkpoint bytes that load without running code: ``torch.save`` of plain containers, tensors and numbers,
read back with ``torch.load(weights_only=True)`` onto the CPU (a checkpoint of a GPU learner loads anywhere; the
learner then moves it to its device). Numpy arrays travel as tagged tensors and come back as arrays."""
from __future__ import annotations

import io
import pickle
from collections.abc import Callable, Mapping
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


class CheckpointError(ValueError):
    """A checkpoint that cannot be read or restored: the message names the file (or ``source``) and what is wrong,
    and never suggests loading it with code execution enabled."""


def load_checkpoint(data: bytes, source: str = "checkpoint") -> Any:
    """The tree :func:`checkpoint_bytes` wrote; a :class:`CheckpointError` (a ValueError) naming ``source`` when the
    bytes are truncated, corrupt or hold anything but plain data (no code runs while loading)."""
    try:
        return _unpack(torch.load(io.BytesIO(data), map_location="cpu", weights_only=True))
    except Exception as exc:  # torch raises several types on truncated or foreign files
        raise CheckpointError(f"{source}: not a readable distirl checkpoint: {_why_unreadable(exc, data)}") from None


def _why_unreadable(exc: Exception, data: bytes) -> str:
    """What is wrong with a file torch could not load, in our words: torch's own text advises loading the file with
    ``weights_only=False``, which would run whatever code it holds, so it is never passed on."""
    if not data:
        return "the file is empty"
    if isinstance(exc, pickle.UnpicklingError) and "Unsupported global" in str(exc):
        return ("it holds Python objects besides plain data (containers, numbers, strings, tensors, arrays): it is "
                "not a distirl checkpoint, or it has been tampered with; nothing in it was run")
    return f"it is damaged (truncated or corrupt) or not a distirl checkpoint ({type(exc).__name__})"


_TYPE_NAMES = {int: "an integer", float: "a number", str: "a string", dict: "a mapping", list: "a list",
               bool: "a boolean"}


def _describe(types: tuple[type, ...]) -> str:
    return " or ".join(_TYPE_NAMES.get(t, t.__name__) for t in types)


def check_keys(tree: Any, required: Mapping[str, type | tuple[type, ...]], source: str = "checkpoint", *,
               optional: Mapping[str, type | tuple[type, ...]] | None = None, where: str = "") -> None:
    """A :class:`CheckpointError` naming ``source`` and the key unless ``tree`` is a mapping holding every key of
    ``required`` and the keys of ``optional`` it has, each of the type given (``int`` takes no booleans, ``float``
    takes integers too; integer counters must be >= 0). ``where`` prefixes key names (a section: ``'sampling.'``)."""
    if not isinstance(tree, dict):
        what = f"section '{where.rstrip('.')}'" if where else "the checkpoint"
        raise CheckpointError(f"{source}: {what} is {type(tree).__name__}, expected a mapping of named states")
    for key, types in [*required.items(), *(optional or {}).items()]:
        if key not in tree:
            if key in required:
                raise CheckpointError(f"{source}: key '{where}{key}' is missing")
            continue
        types = types if isinstance(types, tuple) else (types,)
        value = tree[key]
        allowed = types + ((int,) if float in types else ())
        if isinstance(value, bool) and bool not in types or not isinstance(value, allowed):
            raise CheckpointError(f"{source}: key '{where}{key}' must be {_describe(types)}, got "
                                  f"{type(value).__name__} {_short(value)}")
        if int in types and isinstance(value, int) and not isinstance(value, bool) and value < 0:
            raise CheckpointError(f"{source}: key '{where}{key}' must be >= 0, got {value}")


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def restore_section(source: str, key: str, restore: Callable[[Any], Any], ckpt: dict[str, Any]) -> None:
    """``restore(ckpt[key])``; a section that does not fit (a missing entry, a shape or type that differs) is a
    :class:`~distirl.nets.checkpoint.CheckpointError` naming ``source`` and ``key``."""
    try:
        restore(ckpt[key])
    except KeyError as exc:
        raise CheckpointError(f"{source}: key '{key}' does not fit this learner: it lacks the entry {exc}") \
            from None
    except (ValueError, RuntimeError, TypeError, IndexError, AttributeError) as exc:
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise CheckpointError(f"{source}: key '{key}' does not fit this learner: {text[:300]}") from None


def check_reward_learner_state(ckpt: dict[str, Any], source: str, expected: bool | None) -> None:
    """A :class:`~distirl.nets.checkpoint.CheckpointError` when ``ckpt`` holds a reward learner's state (key
    ``reward_learner``) and ``expected`` is False, or lacks one and it is True (None: either)."""
    if expected is None or expected == ("reward_learner" in ckpt):
        return
    if expected:
        raise CheckpointError(f"{source}: key 'reward_learner' is missing: a checkpoint of a plain RL job, without "
                              "the reward learner (discriminator) this imitation job trains")
    raise CheckpointError(f"{source}: a checkpoint of an imitation job (it holds a reward learner's state, key "
                          "'reward_learner'), not of a plain RL job")
