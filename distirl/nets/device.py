"""Where a learner's networks live: ``learner.device`` (``cpu``, ``cuda``, ``cuda:N`` or ``auto``) resolved against
this torch build and this process's GPUs, and the two conversions every update needs (numpy in, numpy out).

Rollout workers, the evaluation actor and checkpoints stay on the CPU: weights leave a learner as numpy arrays and
checkpoints load onto the CPU first (:func:`distirl.nets.checkpoint.load_checkpoint`), then onto the learner's device.
"""
from __future__ import annotations

import itertools
import re

import numpy as np
import torch

DEVICE_CHOICES = ("auto", "cpu", "cuda")
"""``learner.device`` values (``cuda:N`` names one GPU)."""


def check_device_name(name: str) -> None:
    """A ValueError naming ``learner.device`` unless ``name`` is ``auto``, ``cpu``, ``cuda`` or ``cuda:N``."""
    if name not in DEVICE_CHOICES and not re.fullmatch(r"cuda:\d+", str(name)):
        raise ValueError(f"learner.device must be one of auto, cpu, cuda or cuda:N, got {name!r}")


def wants_gpu(name: str) -> bool:
    """True for ``cuda`` and ``cuda:N`` (a learner actor must then be given a GPU)."""
    return str(name).startswith("cuda")


def resolve_device(name: str) -> torch.device:
    """The torch device ``learner.device`` names in this process: ``auto`` is the first GPU when torch sees one,
    else the CPU; ``cuda`` without a usable GPU is a ValueError that says why (a CPU build of torch, or no GPU
    visible to this process)."""
    check_device_name(name)
    if name == "cpu" or (name == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        why = ("this torch is a CPU build (torch.version.cuda is None): install a CUDA build (README, 'GPU')"
               if torch.version.cuda is None else "no GPU is visible to this process")
        raise ValueError(f"learner.device: {name}, but {why}")
    device = torch.device("cuda" if name == "auto" else name)
    if device.index is not None and device.index >= torch.cuda.device_count():
        raise ValueError(f"learner.device: {name}, but this process sees {torch.cuda.device_count()} GPU(s)")
    return device


def module_device(module: torch.nn.Module) -> torch.device:
    """The device of ``module``'s first parameter or buffer (the CPU for a module with neither)."""
    tensor = next(itertools.chain(module.parameters(), module.buffers()), None)
    return torch.device("cpu") if tensor is None else tensor.device


def to_numpy(t: torch.Tensor) -> np.ndarray:
    """A tensor's values as a numpy array (copied off a GPU; a view of a CPU tensor)."""
    return t.detach().cpu().numpy()
