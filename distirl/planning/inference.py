"""Prediction-only copies of a dynamics network, with the optional fast paths probed before use.

Two fast paths may or may not exist on a given CPU: oneDNN's linear kernel with the bias and ReLU fused into the
product (``torch.ops.mkldnn._linear_pointwise``), and bfloat16 arithmetic (native with AVX-512 BF16 or AMX;
emulated, and slower than float32, on AVX2-only CPUs, where oneDNN's bfloat16 linear does not exist at all).
Each is tried once per number type and layer sizes on fixed inputs and compared with a plain float64 product;
where a probe fails, prediction takes the plain path and says so in one log line. :attr:`InferenceMLP.path`
names the path taken: ``fused-float32``, ``module-float32``, ``fused-bf16`` or ``module-bf16``.
"""
from __future__ import annotations

import copy
import functools
import logging

import torch
from torch import nn

from distirl.hardware import native_bfloat16

log = logging.getLogger(__name__)

PREDICT_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16}
DTYPE_TAGS = {torch.float32: "float32", torch.bfloat16: "bf16"}
PROBE_TOLERANCE = {torch.float32: 1e-4, torch.bfloat16: 0.05}
"""Largest error of a probe, relative to the largest output: float32 rounding, bfloat16's 8-bit mantissa."""
PROBE_ROWS = (64, 257)
"""Batch sizes a probe runs: the smallest fused batch and an odd larger one."""


def _fixed(*shape: int) -> torch.Tensor:
    """Deterministic values in [-1, 1] of ``shape`` (a probe never touches the global RNG)."""
    n = 1
    for s in shape:
        n *= s
    return torch.sin(torch.arange(n, dtype=torch.float64) * 0.7853).reshape(shape)


def _probe_layers(sizes: tuple[int, ...]) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Fixed weights ``(out, in)`` and biases ``(out,)`` of an MLP with layer ``sizes``, scaled like a trained net."""
    return [(_fixed(b, a) / a ** 0.5, 0.1 * _fixed(b)) for a, b in zip(sizes[:-1], sizes[1:])]


def _reference(x: torch.Tensor, layers: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
    """The MLP in float64 (ReLU between layers)."""
    h = x
    for i, (w, b) in enumerate(layers):
        h = h @ w.T + b
        if i < len(layers) - 1:
            h = torch.relu(h)
    return h


def fused_linear(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor, relu: bool) -> torch.Tensor:
    """``x W^T + b`` (then ReLU) in one oneDNN kernel; raises RuntimeError where oneDNN lacks it for the type."""
    return torch.ops.mkldnn._linear_pointwise(x, w, b, "relu" if relu else "none", [None], "")


def _close(got: torch.Tensor, want: torch.Tensor, dtype: torch.dtype) -> bool:
    err = float((got.double() - want).abs().max())
    return bool(torch.isfinite(got).all()) and err <= PROBE_TOLERANCE[dtype] * max(float(want.abs().max()), 1e-6)


@functools.cache
def fused_linear_works(dtype: torch.dtype, sizes: tuple[int, ...]) -> bool:
    """Whether the fused oneDNN linear computes an MLP with layer ``sizes`` in ``dtype`` correctly here."""
    layers = _probe_layers(sizes)
    try:
        for rows in PROBE_ROWS:
            x = _fixed(rows, sizes[0])
            h = x.to(dtype)
            for i, (w, b) in enumerate(layers):
                h = fused_linear(h, w.to(dtype), b.to(dtype), relu=i < len(layers) - 1)
            if h.dtype != dtype or not _close(h, _reference(x, layers), dtype):
                return False
        return True
    except (AttributeError, RuntimeError, NotImplementedError):
        return False


@functools.cache
def module_works(dtype: torch.dtype, sizes: tuple[int, ...]) -> bool:
    """Whether batched matrix products (the :class:`EnsembleMLP` forward pass) compute that MLP in ``dtype``."""
    layers = _probe_layers(sizes)
    try:
        x = _fixed(PROBE_ROWS[0], sizes[0])
        h = x.to(dtype)[None]
        for i, (w, b) in enumerate(layers):
            h = torch.baddbmm(b.to(dtype)[None, None], h, w.to(dtype).T[None])
            if i < len(layers) - 1:
                h = torch.relu(h)
        return h.dtype == dtype and _close(h[0], _reference(x, layers), dtype)
    except (RuntimeError, NotImplementedError):
        return False


_warned: set[str] = set()


def warn_once(message: str) -> None:
    """Log ``message`` as a warning the first time only (per process)."""
    if message not in _warned:
        _warned.add(message)
        log.warning(message)


def choose_path(dtype: torch.dtype, sizes: tuple[int, ...]) -> tuple[torch.dtype, bool]:
    """The number type and whether to use the fused kernels for a network with layer ``sizes`` asked to predict
    in ``dtype``: the fastest path whose probe passes; each fallback is logged once per process."""
    used = dtype
    if dtype != torch.float32 and not module_works(dtype, sizes):
        warn_once(f"prediction in {DTYPE_TAGS[dtype]} fails its probe on this CPU; predicting in float32")
        used = torch.float32
    fused = fused_linear_works(used, sizes)
    if not fused:
        warn_once(f"oneDNN's fused linear in {DTYPE_TAGS[used]} fails its probe on this CPU (layers {sizes}); "
                   "predicting through batched matrix products")
    if used == torch.bfloat16 and not native_bfloat16():
        warn_once("this CPU has no native bfloat16 (no avx512_bf16 or amx_bf16): bfloat16 prediction is "
                   "emulated, and slower than float32")
    return used, fused


class InferenceMLP:
    """An :class:`~distirl.planning.dynamics.EnsembleMLP`'s weights, copied for prediction only:
    ``(N, in) -> (K, N, out)`` in the number type of :attr:`path`.

    Batches of at least ``min_fused_rows`` run each member as a chain of fused oneDNN linear kernels where they
    pass their probe (:func:`fused_linear_works`), which saves a pass over every hidden activation; smaller
    batches (a kernel call costs more there) and CPUs without the kernels use the module itself."""

    min_fused_rows = 64

    def __init__(self, net: nn.Module, dtype: torch.dtype) -> None:
        self.k = net.weights[0].shape[0]
        sizes = (int(net.weights[0].shape[1]),) + tuple(int(w.shape[2]) for w in net.weights)
        self.dtype, self.fused = choose_path(dtype, sizes)
        self.path = f"{'fused' if self.fused else 'module'}-{DTYPE_TAGS[self.dtype]}"
        self.module = copy.deepcopy(net).to(self.dtype) if self.dtype != torch.float32 else net
        # per layer: weights (K, out, in) and biases (K, out), the layout of a linear kernel
        self.layers = [(w.detach().to(self.dtype).transpose(1, 2).contiguous(),
                        b.detach().to(self.dtype)[:, 0].contiguous())
                       for w, b in zip(net.weights, net.biases)] if self.fused else []

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """Outputs ``(K, N, out)`` of inputs ``(N, in)`` (call under ``torch.no_grad``)."""
        x = x.to(self.dtype)
        if x.shape[0] < self.min_fused_rows or not self.fused:
            return self.module(x.unsqueeze(0).expand(self.k, -1, -1))
        last = len(self.layers) - 1
        outs = []
        for m in range(self.k):
            h = x
            for i, (w, b) in enumerate(self.layers):
                h = fused_linear(h, w[m], b[m], relu=i < last)
            outs.append(h)
        return torch.stack(outs)

