"""TRPO pieces against closed forms: CG vs a direct solve, FVP vs an explicit Fisher matrix,
the KL-checked line search, and a full update that respects its trust region."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from distirl.nets.policy import ActorCritic, PolicyConfig
from distirl.rl.trpo import (
    TRPO,
    TRPOConfig,
    backtracking_line_search,
    conjugate_gradient,
    fisher_vector_product,
    fit_value,
    flat_params,
    set_flat_params,
)
from distirl.types import Batch

pytestmark = pytest.mark.usefixtures("one_torch_thread")



def test_conjugate_gradient_matches_numpy_solve():
    rng = np.random.default_rng(0)
    for n in (3, 8, 20):
        m = rng.normal(size=(n, n))
        a = m @ m.T + 0.5 * np.eye(n)
        b = rng.normal(size=n)
        A = torch.tensor(a)
        x = conjugate_gradient(lambda v: A @ v, torch.tensor(b), iters=4 * n, residual_tol=1e-20)
        np.testing.assert_allclose(x.numpy(), np.linalg.solve(a, b), rtol=1e-6, atol=1e-8)


def test_conjugate_gradient_exact_in_n_steps_on_diagonal():
    d = torch.tensor([1.0, 2.0, 5.0], dtype=torch.float64)
    b = torch.tensor([1.0, -1.0, 3.0], dtype=torch.float64)
    x = conjugate_gradient(lambda v: d * v, b, iters=3, residual_tol=0.0)
    np.testing.assert_allclose(x.numpy(), (b / d).numpy(), rtol=1e-10)


def tiny_policy(seed: int = 0) -> ActorCritic:
    torch.manual_seed(seed)
    obs = gym.spaces.Box(-1, 1, (2,), np.float32)
    act = gym.spaces.Box(-1, 1, (2,), np.float32)
    pol = ActorCritic(obs, act, PolicyConfig(hidden=(3,), normalize_obs=False, init_log_std=-0.3))
    with torch.no_grad():  # a non-trivial output layer, so the mean's Jacobian is not ~0
        pol.actor[-1].weight.normal_(0, 0.5)
        pol.log_std.copy_(torch.tensor([-0.3, 0.2]))
    return pol


def explicit_fisher(pol: ActorCritic, x: torch.Tensor) -> np.ndarray:
    """Closed-form Fisher of a diagonal Gaussian, averaged over states, in the order
    (log_std, actor parameters...): 2 I on log sigma, mean_s J_mu(s)^T diag(1/sigma^2) J_mu(s) on the mean's."""
    mean_params = list(pol.actor.parameters())
    n_std = pol.act_dim
    m = sum(p.numel() for p in mean_params)
    f = np.zeros((n_std + m, n_std + m))
    sigma2 = pol.log_std.detach().exp().numpy() ** 2
    for s in x:
        rows = []
        for k in range(pol.act_dim):
            out = pol.actor(s[None])[0, k]
            g = torch.autograd.grad(out, mean_params)
            rows.append(torch.cat([gi.reshape(-1) for gi in g]).numpy())
        J = np.stack(rows)                       # (act_dim, m)
        f[n_std:, n_std:] += J.T @ np.diag(1 / sigma2) @ J
    f[n_std:, n_std:] /= len(x)
    f[:n_std, :n_std] = 2.0 * np.eye(n_std)
    return f


def test_fisher_vector_product_matches_explicit_fisher():
    pol = tiny_policy()
    named = [(n, p) for n, p in pol.named_parameters() if not n.startswith("critic")]
    assert [n for n, _ in named] == ["log_std"] + [f"actor.{n}" for n, _ in pol.actor.named_parameters()]
    params = [p for _, p in named]
    x = torch.randn(16, 2)
    with torch.no_grad():
        old = pol.distribution(x)
    kl = torch.distributions.kl_divergence(old, pol.distribution(x)).sum(-1).mean()
    F = explicit_fisher(pol, x)
    damping = 0.1
    rng = np.random.default_rng(1)
    for _ in range(4):
        v = torch.tensor(rng.normal(size=F.shape[0]), dtype=torch.float32)
        got = fisher_vector_product(kl, params, v, damping).numpy()
        np.testing.assert_allclose(got, F @ v.numpy() + damping * v.numpy(), rtol=1e-4, atol=1e-5)


def quadratic_problem(max_kl: float):
    """loss(x) = -c.x, kl(x) = 0.5 ||x||^2: exact, so the accepted fraction is known."""
    c = torch.tensor([1.0, 2.0], dtype=torch.float64)
    return (lambda x: (float(-(c @ x)), float(0.5 * x @ x))), c


def test_line_search_rejects_kl_breaking_steps():
    max_kl = 0.01
    f, c = quadratic_problem(max_kl)
    x0 = torch.zeros(2, dtype=torch.float64)
    direction = c / c.norm()
    fullstep = direction * np.sqrt(2 * max_kl) * 3.0      # kl(full) = 9 max_kl, kl(half) = 2.25, kl(quarter) = 0.56
    res = backtracking_line_search(f, x0, fullstep, loss0=0.0, expected_improve=float(c @ fullstep),
                                   max_kl=max_kl, backtrack_coef=0.5, max_backtracks=10)
    assert res.accepted and res.step_frac == 0.25 and res.backtracks == 3
    assert res.kl <= max_kl
    np.testing.assert_allclose(res.x.numpy(), 0.25 * fullstep.numpy())
    # the same search with the KL bound below the smallest fraction's KL accepts nothing
    tight = backtracking_line_search(f, x0, fullstep, loss0=0.0, expected_improve=float(c @ fullstep),
                                     max_kl=1e-12, backtrack_coef=0.5, max_backtracks=5)
    assert not tight.accepted and torch.equal(tight.x, x0)


def test_line_search_rejects_steps_that_do_not_improve():
    f, c = quadratic_problem(0.01)
    x0 = torch.zeros(2, dtype=torch.float64)
    uphill = -c * 1e-3                                      # within the KL bound but the loss rises
    res = backtracking_line_search(f, x0, uphill, loss0=0.0, expected_improve=1.0, max_kl=0.01)
    assert not res.accepted and res.step_frac == 0.0


def test_update_keeps_mean_kl_within_radius_and_improves_surrogate():
    pol = tiny_policy(3)
    cfg = TRPOConfig(max_kl=0.005, vf_iters=5)
    trpo = TRPO(pol, cfg)
    rng = np.random.default_rng(0)
    n = 256
    obs = rng.normal(size=(n, 2)).astype(np.float32)
    acts, lps, vals = pol.act(obs)
    adv = (acts[:, 0] - acts[:, 1]).astype(np.float32)     # favours a0 > a1: a learnable direction
    batch = Batch(obs=obs, actions=acts.astype(np.float32), log_probs=lps.astype(np.float32), advantages=adv,
                  returns=adv.copy(), values=vals.astype(np.float32))
    x = torch.as_tensor(obs)
    with torch.no_grad():
        old = pol.distribution(x)
    before = flat_params(trpo.params)
    m = trpo.update(batch)
    assert not torch.equal(before, flat_params(trpo.params))
    with torch.no_grad():
        new = pol.distribution(x)
        kl = torch.distributions.kl_divergence(old, new).sum(-1).mean().item()
    assert m["accepted"] == 1.0 and 0 < kl <= cfg.max_kl * (1 + 1e-4)
    assert abs(kl - m["policy_kl"]) < 1e-6
    # the accepted step raises E[ratio * A_normalised]
    a = torch.as_tensor(adv)
    a = (a - a.mean()) / (a.std() + 1e-8)
    act_t = torch.as_tensor(acts)
    ratio = torch.exp(pol.log_prob(new, act_t) - pol.log_prob(old, act_t))
    assert float((ratio * a).mean()) > 0.0   # 0 at the old policy
    # the step taken is the full KL-scaled step or a backtracked fraction of it
    assert m["step_frac"] in [0.5 ** j for j in range(cfg.max_backtracks)]


def test_lbfgs_value_fit_starts_afresh_on_each_batch():
    """A fit on batch B from weights w gives the same result whether or not the optimiser fitted batch A
    before: no curvature pairs or gradients carry over from another batch's objective."""
    pol = tiny_policy(4)
    cfg = TRPOConfig(vf_iters=5)
    rng = np.random.default_rng(1)
    xa, xb = (torch.as_tensor(rng.normal(size=(64, 2)), dtype=torch.float32) for _ in range(2))
    ra, rb = torch.sin(3 * xa[:, 0]), xb[:, 1] ** 2
    critic = list(pol.critic.parameters())
    w = flat_params(critic)

    def fit(x: torch.Tensor, r: torch.Tensor, opt: torch.optim.Optimizer) -> torch.Tensor:
        fit_value(pol.critic, x, r, cfg, opt, np.random.default_rng(0))
        return flat_params(critic)

    def lbfgs() -> torch.optim.Optimizer:
        return torch.optim.LBFGS(critic, lr=1.0, max_iter=cfg.vf_iters, line_search_fn="strong_wolfe")

    fresh = fit(xb, rb, lbfgs())
    set_flat_params(critic, w)
    used = lbfgs()
    fit(xa, ra, used)
    set_flat_params(critic, w)
    after_a = fit(xb, rb, used)
    assert not torch.equal(fresh, w)
    torch.testing.assert_close(after_a, fresh, rtol=0, atol=1e-6)
