"""Adam with torch's fused CPU kernel where it runs here (about 3x faster per step than the per-tensor loop on
the small networks of this project), else the multi-tensor ``foreach`` form: the same update rule either way.
The fused kernel is probed once per process on a tiny problem whose answer is known."""
from __future__ import annotations

import functools
from collections.abc import Iterable
from typing import Any

import torch


@functools.cache
def fused_adam_works() -> bool:
    """True when a fused Adam step runs and takes the known first step (-lr * sign(grad)) on this CPU."""
    try:
        p = torch.nn.Parameter(torch.zeros(8))
        p.grad = torch.linspace(-1.0, 1.0, 8)
        torch.optim.Adam([p], lr=0.1, fused=True).step()
    except (RuntimeError, TypeError, ValueError):
        return False
    want = -0.1 * torch.sign(torch.linspace(-1.0, 1.0, 8))
    return bool(torch.allclose(p.detach(), want, atol=1e-6))


def _kernel() -> dict[str, bool | None]:
    return {"fused": True, "foreach": None} if fused_adam_works() else {"fused": None, "foreach": True}


class Adam(torch.optim.Adam):
    """Adam whose kernel is this machine's choice, also after loading a checkpoint written on another machine
    (an optimiser's state dict carries the kernel flags of the machine that saved it)."""

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Load ``state_dict``, then pick this machine's kernel again."""
        super().load_state_dict(state_dict)
        for group in self.param_groups:
            group.update(_kernel())


def adam(params: Iterable[Any], **kwargs: Any) -> Adam:
    """``torch.optim.Adam(params, **kwargs)``, fused when :func:`fused_adam_works`, else ``foreach``."""
    return Adam(params, **_kernel(), **kwargs)
