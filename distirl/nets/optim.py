"""Adam on torch's fused CPU kernel, called once per parameter group, where a probe says the call runs here; else
torch's multi-tensor ``foreach`` Adam: the same update rule either way. On the small networks of this project an
optimiser step is mostly Python around the kernel, so the direct call (no grouping by device, no per-step checks)
is about 3x faster than ``torch.optim.Adam(fused=True).step()`` and 6x faster than the ``foreach`` form. The probe
runs once per process on a tiny problem whose answer is known. Also the global gradient-norm clip in two
multi-tensor operations."""
from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from typing import Any

import torch


def fused_step(params: list[torch.Tensor], group: dict[str, Any], state: dict[torch.Tensor, dict[str, Any]]) -> None:
    """One Adam step of the ``params`` (all with gradients) of ``group`` by ``torch._fused_adam_``, their moments
    and step counts in ``state`` (``torch.optim.Adam``'s layout, so checkpoints move between the two forms)."""
    for p in params:
        if p not in state or not state[p]:
            state[p] = {"step": torch.zeros((), dtype=torch.float32, device=p.device),
                        "exp_avg": torch.zeros_like(p, memory_format=torch.preserve_format),
                        "exp_avg_sq": torch.zeros_like(p, memory_format=torch.preserve_format)}
    s = [state[p] for p in params]
    steps = [x["step"] for x in s]
    beta1, beta2 = group["betas"]
    with torch.no_grad():
        torch._foreach_add_(steps, 1)
        torch._fused_adam_(params, [p.grad for p in params], [x["exp_avg"] for x in s],
                           [x["exp_avg_sq"] for x in s], [], steps, lr=float(group["lr"]), beta1=float(beta1),
                           beta2=float(beta2), weight_decay=float(group["weight_decay"]), eps=float(group["eps"]),
                           amsgrad=False, maximize=False)


@functools.cache
def fused_adam_works() -> bool:
    """True when :func:`fused_step` runs and takes the known first step (-lr * sign(grad)) on this CPU."""
    try:
        p = torch.nn.Parameter(torch.zeros(8))
        p.grad = torch.linspace(-1.0, 1.0, 8)
        fused_step([p], {"lr": 0.1, "betas": (0.9, 0.999), "weight_decay": 0.0, "eps": 1e-8}, {})
    except (RuntimeError, TypeError, ValueError, AttributeError):
        return False
    want = -0.1 * torch.sign(torch.linspace(-1.0, 1.0, 8))
    return bool(torch.allclose(p.detach(), want, atol=1e-6))


def _kernel() -> dict[str, bool | None]:
    return {"fused": True, "foreach": None} if fused_adam_works() else {"fused": None, "foreach": True}


def _direct(group: dict[str, Any]) -> bool:
    return bool(group.get("fused")) and not (group["amsgrad"] or group["maximize"] or group["differentiable"]
                                             or group["capturable"] or isinstance(group["lr"], torch.Tensor))


class Adam(torch.optim.Adam):
    """Adam whose kernel is this machine's choice, also after loading a checkpoint written on another machine
    (an optimiser's state dict carries the kernel flags of the machine that saved it)."""

    def step(self, closure: Any = None) -> Any:
        """One step of every group: by :func:`fused_step` where the group is on the fused kernel, else torch's."""
        if closure is not None or not all(_direct(g) for g in self.param_groups):
            return super().step(closure)
        for group in self.param_groups:
            params = [p for p in group["params"] if p.grad is not None]
            if params:
                fused_step(params, group, self.state)
        return None

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Load ``state_dict``, then pick this machine's kernel again (step counts as that kernel keeps them)."""
        super().load_state_dict(state_dict)
        for group in self.param_groups:
            group.update(_kernel())
            for p in group["params"]:
                if "step" in self.state.get(p, {}):
                    step = torch.as_tensor(self.state[p]["step"], dtype=torch.float32)
                    self.state[p]["step"] = step.to(p.device) if group["fused"] else step.cpu()


def adam(params: Iterable[Any], **kwargs: Any) -> Adam:
    """``torch.optim.Adam(params, **kwargs)``, fused when :func:`fused_adam_works`, else ``foreach``."""
    return Adam(params, **_kernel(), **kwargs)


def clip_grad_norm(params: Sequence[torch.Tensor], max_norm: float) -> float:
    """Scale the gradients in place so that their global L2 norm is at most ``max_norm`` (the rule of
    ``torch.nn.utils.clip_grad_norm_``: factor max_norm / (norm + 1e-6) when below 1); returns the norm before."""
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return 0.0
    with torch.no_grad():
        norm = float(torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads))))
        coef = max_norm / (norm + 1e-6)
        if coef < 1.0:
            torch._foreach_mul_(grads, coef)
    return norm
