"""Adam's fused kernel and its fallback take the same steps, and a checkpoint moves between machines that have
different kernels."""
from __future__ import annotations

import torch

from distirl.nets import optim


def _fit(make, steps: int = 30) -> torch.Tensor:
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(5, 16), torch.nn.Tanh(), torch.nn.Linear(16, 1))
    opt = make(net.parameters())
    x, y = torch.randn(64, 5), torch.randn(64, 1)
    for _ in range(steps):
        opt.zero_grad()
        ((net(x) - y) ** 2).mean().backward()
        opt.step()
    return torch.cat([p.detach().reshape(-1) for p in net.parameters()])


def test_both_kernels_take_the_plain_loops_steps(monkeypatch):
    plain = _fit(lambda p: torch.optim.Adam(p, lr=1e-2, weight_decay=1e-3, foreach=False))
    chosen = _fit(lambda p: optim.adam(p, lr=1e-2, weight_decay=1e-3))
    fused = optim.adam([torch.nn.Parameter(torch.zeros(1))]).param_groups[0]["fused"]
    assert fused == (True if optim.fused_adam_works() else None)      # this machine's choice
    monkeypatch.setattr(optim, "fused_adam_works", lambda: False)
    fallback = _fit(lambda p: optim.adam(p, lr=1e-2, weight_decay=1e-3))
    assert optim.adam([torch.nn.Parameter(torch.zeros(1))]).param_groups[0]["foreach"] is True
    assert (plain - _fit(lambda p: torch.optim.Adam(p, lr=1e-2), steps=1)).abs().max() > 1e-3   # it trains
    torch.testing.assert_close(chosen, plain, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(fallback, plain, rtol=1e-5, atol=1e-6)


def test_a_fused_checkpoint_loads_where_only_the_fallback_runs(monkeypatch):
    p = torch.nn.Parameter(torch.ones(3))
    p.grad = torch.ones(3)
    saved = torch.optim.Adam([p], lr=0.1, fused=True)     # as written on a machine with the fused kernel
    saved.step()
    monkeypatch.setattr(optim, "fused_adam_works", lambda: False)
    q = torch.nn.Parameter(p.detach().clone())
    q.grad = torch.ones(3)
    opt = optim.adam([q], lr=0.1)
    opt.load_state_dict(saved.state_dict())
    assert opt.param_groups[0]["fused"] is None and opt.param_groups[0]["foreach"] is True
    opt.step()
    assert torch.allclose(q.detach(), torch.full((3,), 0.8), atol=1e-5) and int(opt.state[q]["step"]) == 2

