"""tanh on numpy's kernel agrees with torch.tanh in value and gradient, is taken only where it may be, and a probe
that finds numpy disagreeing sends everything back to torch.tanh."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from distirl.data.demos import Transitions
from distirl.irl.gail import GAIL, GAILConfig
from distirl.nets import activations
from distirl.nets.activations import MIN_ELEMENTS, activation, numpy_path, tanh


@pytest.fixture
def torch_only(monkeypatch):
    """The machine where the probe failed: every tanh is torch.tanh."""
    monkeypatch.setattr(activations, "numpy_tanh_works", lambda: False)


def _value_and_grad(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    x = x.clone().requires_grad_(True)
    y = tanh(x)
    (y * torch.linspace(-1.0, 1.0, y.numel()).reshape(y.shape)).sum().backward()
    return y.detach(), x.grad


@pytest.mark.parametrize("path", ["this machine's choice", "torch only"])
def test_tanh_matches_torch_tanh_in_value_and_gradient(path, request):
    if path == "torch only":
        request.getfixturevalue("torch_only")
    x = torch.linspace(-9.0, 9.0, 4 * MIN_ELEMENTS).reshape(-1, 128)
    assert numpy_path(x) == (path != "torch only" and activations.numpy_tanh_works())
    y, g = _value_and_grad(x)
    want_y = torch.tanh(x)
    want_g = torch.linspace(-1.0, 1.0, x.numel()).reshape(x.shape) * (1 - want_y ** 2)
    assert activations.ulp_distance(y, want_y).max() <= activations.MAX_ULP
    torch.testing.assert_close(g, want_g, rtol=1e-5, atol=1e-6)   # 1 - y^2 near saturation
    with torch.no_grad():
        assert activations.ulp_distance(tanh(x), want_y).max() <= activations.MAX_ULP


def test_only_large_contiguous_float32_cpu_tensors_take_numpy():
    big = torch.zeros(MIN_ELEMENTS)
    assert not numpy_path(torch.zeros(MIN_ELEMENTS - 1))
    assert not numpy_path(big.double())
    assert not numpy_path(torch.zeros(256, 256).t()[:, :200])
    assert numpy_path(big) == activations.numpy_tanh_works()


def test_a_probe_that_finds_numpy_disagreeing_falls_back(monkeypatch):
    activations.numpy_tanh_works.cache_clear()
    monkeypatch.setattr(activations.np, "tanh", lambda x, out=None: np.clip(x, -1.0, 1.0).astype(np.float32))
    try:
        assert not activations.numpy_tanh_works()
        x = torch.linspace(-3.0, 3.0, MIN_ELEMENTS)
        assert not numpy_path(x)
        torch.testing.assert_close(tanh(x), torch.tanh(x), rtol=0, atol=0)
    finally:
        activations.numpy_tanh_works.cache_clear()


def test_ulp_distance_counts_units_in_the_last_place():
    one = torch.tensor([1.0, 0.0, float("nan"), float("inf")])
    nxt = torch.from_numpy(np.nextafter(one.numpy(), np.float32(2.0)))
    assert activations.ulp_distance(one, one).tolist() == [0.0, 0.0, 0.0, 0.0]
    assert activations.ulp_distance(nxt[:1], one[:1]).item() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="unknown activation 'gelu'"):
        activation("gelu")


def _transitions(n: int, shift: float, seed: int) -> Transitions:
    rng = np.random.default_rng(seed)
    obs = rng.normal(shift, 1.0, (n, 11)).astype(np.float32)
    return Transitions(obs=obs, actions=rng.normal(shift, 1.0, (n, 3)).astype(np.float32), next_obs=obs,
                       done=np.zeros(n, bool))


def _discriminator_after_steps(steps: int = 6) -> torch.Tensor:
    policy, expert = _transitions(1024, 0.5, seed=1), _transitions(1024, 0.0, seed=2)
    d = GAIL(obs_dim=11, act_dim=3, config=GAILConfig(hidden=(100, 100), minibatch_size=1024), expert=expert, seed=0)
    for _ in range(steps):
        d.train_step(policy, expert)
    return torch.cat([p.detach().reshape(-1) for p in d.net.parameters()])


def test_a_discriminator_trains_the_same_on_either_tanh(monkeypatch):
    chosen = _discriminator_after_steps()
    monkeypatch.setattr(activations, "numpy_tanh_works", lambda: False)
    plain = _discriminator_after_steps()
    assert (plain - _discriminator_after_steps(0)).abs().max() > 1e-3     # the steps moved it
    torch.testing.assert_close(chosen, plain, rtol=0, atol=2e-5)   # measured 7.6e-7 against steps of ~1.8e-3
