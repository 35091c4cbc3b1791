"""Hidden-layer activations by name, and tanh of large tensors on numpy's kernel where it agrees with torch's.

torch's CPU tanh costs about 3 ns per float32 element on the AMD EPYC measured (every ``ATEN_CPU_CAPABILITY``
level alike), ten times its sigmoid; numpy's vectorised float32 tanh costs about 0.3 ns. A discriminator evaluates
its tanh MLP on tens of thousands of rows per update, so there tanh is half of the forward pass. :func:`tanh` runs
numpy's kernel for large float32 CPU tensors outside ``torch.compile``, where a probe has found numpy's results
within :data:`MAX_ULP` units in the last place of torch's on this machine; everything else (small tensors, other
dtypes and devices, compiled graphs, a probe that fails) takes ``torch.tanh``. The backward pass is torch's
``tanh_backward`` on the saved output either way.
"""
from __future__ import annotations

import functools

import numpy as np
import torch
from torch import nn

MIN_ELEMENTS = 32768
"""Tensors smaller than this take ``torch.tanh``: below it the Python around the numpy call costs what it saves."""
MAX_ULP = 2.0
"""Largest disagreement with ``torch.tanh`` the probe accepts, in float32 units in the last place."""


def ulp_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """|a - b| in float32 units in the last place of ``b`` (NaN where exactly one of them is NaN, 0 where both)."""
    a64, b64 = a.double(), b.double()
    spacing = torch.from_numpy(np.spacing(np.abs(b.numpy()).astype(np.float32))).double()
    d = (a64 - b64).abs() / spacing
    both_nan = a.isnan() & b.isnan()
    return torch.where(both_nan | (a64 == b64), torch.zeros_like(d), d)


def probe_inputs() -> torch.Tensor:
    """The probe's float32 inputs: a dense grid over [-12, 12], tiny and huge magnitudes, signed zeros, inf, NaN."""
    grid = torch.linspace(-12.0, 12.0, MIN_ELEMENTS + 1)
    special = torch.tensor([0.0, -0.0, 1e-30, -1e-30, 1e-7, -1e-7, 1e-3, 30.0, -30.0, 1e30, -1e30,
                            float("inf"), -float("inf"), float("nan")])
    return torch.cat([grid, special, grid * 1e-4]).float()


@functools.cache
def numpy_tanh_works() -> bool:
    """True when numpy's float32 tanh runs here and agrees with ``torch.tanh`` within :data:`MAX_ULP` on
    :func:`probe_inputs` (signs, infinities and NaN included)."""
    x = probe_inputs()
    try:
        got = torch.from_numpy(np.tanh(x.numpy()))
    except (TypeError, ValueError, RuntimeError, FloatingPointError):
        return False
    want = torch.tanh(x)
    if got.dtype != torch.float32 or got.shape != want.shape:
        return False
    same_sign = torch.equal(torch.signbit(got[~want.isnan()]), torch.signbit(want[~want.isnan()]))
    return bool(same_sign and ulp_distance(got, want).max() <= MAX_ULP)


def numpy_path(x: torch.Tensor) -> bool:
    """Whether :func:`tanh` of ``x`` runs on numpy's kernel (see the module docstring)."""
    return (x.device.type == "cpu" and x.dtype == torch.float32 and x.numel() >= MIN_ELEMENTS
            and x.is_contiguous() and not torch.compiler.is_compiling() and numpy_tanh_works())


def _numpy_tanh(x: torch.Tensor) -> torch.Tensor:
    y = torch.empty_like(x, memory_format=torch.contiguous_format)
    np.tanh(x.detach().numpy(), out=y.numpy())
    return y


class _NumpyTanh(torch.autograd.Function):
    """tanh forward on numpy's kernel; backward ``tanh_backward(grad, y)`` as ``torch.tanh``'s."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        y = _numpy_tanh(x)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        (y,) = ctx.saved_tensors
        return torch.ops.aten.tanh_backward(grad, y)


def tanh(x: torch.Tensor) -> torch.Tensor:
    """Elementwise tanh: numpy's kernel where :func:`numpy_path` holds, else ``torch.tanh``."""
    if not numpy_path(x):
        return torch.tanh(x)
    if torch.is_grad_enabled() and x.requires_grad:
        return _NumpyTanh.apply(x)
    return _numpy_tanh(x)


class Tanh(nn.Module):
    """``nn.Tanh`` through :func:`tanh` (no parameters: state dicts are those of ``nn.Tanh``)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return tanh(x)


ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": Tanh, "relu": nn.ReLU}
"""The hidden activations a config may name."""


def activation(name: str) -> nn.Module:
    """A fresh activation module for the config name ``name`` (``tanh`` or ``relu``)."""
    if name not in ACTIVATIONS:
        raise ValueError(f"unknown activation {name!r}; expected one of {sorted(ACTIVATIONS)}")
    return ACTIVATIONS[name]()
