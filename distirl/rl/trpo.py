"""Trust region policy optimisation (Schulman et al. 2015, "Trust Region Policy Optimization").

The natural-gradient direction ``x ~= H^-1 g`` comes from conjugate gradient on Fisher-vector
products (the Hessian of the mean KL at the old policy, plus damping); the step is scaled to the KL
radius, ``sqrt(2 delta / x^T H x) x``, and a backtracking line search accepts the first fraction
``alpha^j`` that improves the surrogate and keeps the sample mean KL <= delta. The value function is
fitted separately by L-BFGS (as in the EI339 seed, 25 iterations, L2 1e-3) or by Adam epochs.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from torch import nn

from distirl.nets.collective import Collective, Solo, my_rows, reduce_gradients, reduce_scalars, share_mean
from distirl.nets.optim import adam
from distirl.nets.policy import ActorCritic
from distirl.rl.gae import standardize_advantages
from distirl.types import Batch


@dataclass(frozen=True)
class TRPOConfig:
    """Hyper-parameters of the TRPO update (defaults after the EI339 seed's pytorch-trpo fork)."""

    gamma: float = 0.99
    """Discount factor."""
    lam: float = 0.97
    """GAE lambda (the seed's tau)."""
    max_kl: float = 0.01
    """Trust-region radius delta on the sample mean KL(pi_old || pi_new)."""
    damping: float = 0.1
    """Added to the Fisher-vector product: (F + damping I) v."""
    cg_iters: int = 10
    """Conjugate-gradient iterations."""
    backtrack_coef: float = 0.5
    """Line-search shrink factor alpha."""
    max_backtracks: int = 10
    """Line-search steps K (fractions alpha^0 ... alpha^(K-1))."""
    accept_ratio: float = 0.1
    """Accept a step only if actual improvement >= accept_ratio * expected (linear) improvement."""
    ent_coef: float = 0.0
    """Entropy bonus weight in the surrogate (the GAIL paper's lambda H(pi))."""
    normalize_advantages: bool = True
    """Standardise advantages over the batch."""
    vf_optimizer: Literal["lbfgs", "adam"] = "lbfgs"
    """How the value function is fitted to the returns."""
    vf_iters: int = 25
    """L-BFGS iterations, or Adam epochs over the batch."""
    vf_lr: float = 1e-3
    """Adam step size (L-BFGS uses a unit step with a strong-Wolfe line search)."""
    vf_minibatch_size: int = 256
    """Adam minibatch size."""
    vf_l2: float = 1e-3
    """L2 penalty on the value network's weights."""

    def __post_init__(self) -> None:
        if not 0.0 < self.gamma <= 1.0 or not 0.0 <= self.lam <= 1.0:
            raise ValueError(f"trpo.gamma must be in (0, 1] and trpo.lam in [0, 1], got {self.gamma}, {self.lam}")
        if self.max_kl <= 0 or self.damping < 0:
            raise ValueError(f"trpo.max_kl must be > 0 and trpo.damping >= 0, got {self.max_kl}, {self.damping}")
        if not 0.0 < self.backtrack_coef < 1.0:
            raise ValueError(f"trpo.backtrack_coef must be in (0, 1), got {self.backtrack_coef}")
        if self.cg_iters < 1 or self.max_backtracks < 1 or self.vf_iters < 1 or self.vf_minibatch_size < 1:
            raise ValueError("trpo.cg_iters, max_backtracks, vf_iters and vf_minibatch_size must be >= 1")


def flat_params(params: Sequence[torch.Tensor]) -> torch.Tensor:
    """The parameters concatenated into one vector (a copy)."""
    return torch.cat([p.detach().reshape(-1) for p in params])


def set_flat_params(params: Sequence[torch.Tensor], flat: torch.Tensor) -> None:
    """Write the vector ``flat`` back into ``params`` in order."""
    i = 0
    with torch.no_grad():
        for p in params:
            n = p.numel()
            p.copy_(flat[i:i + n].view_as(p))
            i += n
    if i != flat.numel():
        raise ValueError(f"flat vector has {flat.numel()} entries, the parameters {i}")


def flat_grad(y: torch.Tensor, params: Sequence[torch.Tensor], *, create_graph: bool = False) -> torch.Tensor:
    """dy/dparams as one vector (zeros for parameters y does not depend on)."""
    grads = torch.autograd.grad(y, list(params), create_graph=create_graph, retain_graph=True, allow_unused=True)
    return torch.cat([(torch.zeros_like(p) if g is None else g).reshape(-1) for g, p in zip(grads, params)])


def conjugate_gradient(Avp: Callable[[torch.Tensor], torch.Tensor], b: torch.Tensor, iters: int = 10,
                       residual_tol: float = 1e-10) -> torch.Tensor:
    """Approximate x = A^-1 b for symmetric positive-definite A given only v -> A v (Hestenes-Stiefel)."""
    x = torch.zeros_like(b)
    r = b.clone()
    p = b.clone()
    rdotr = torch.dot(r, r)
    for _ in range(iters):
        if rdotr < residual_tol:
            break
        Ap = Avp(p)
        alpha = rdotr / torch.dot(p, Ap)
        x += alpha * p
        r -= alpha * Ap
        new_rdotr = torch.dot(r, r)
        p = r + (new_rdotr / rdotr) * p
        rdotr = new_rdotr
    return x


def fisher_vector_product(kl: torch.Tensor, params: Sequence[torch.Tensor], v: torch.Tensor,
                          damping: float = 0.0, grad_kl: torch.Tensor | None = None) -> torch.Tensor:
    """(F + damping I) v with F the Hessian of the mean KL at the old policy (= the Fisher matrix there).

    ``kl`` is the mean KL(pi_old || pi_theta) as a graph of ``params``; ``grad_kl`` may pass a
    precomputed ``flat_grad(kl, params, create_graph=True)`` to reuse across products.
    """
    g = flat_grad(kl, params, create_graph=True) if grad_kl is None else grad_kl
    return flat_grad(torch.dot(g, v.detach()), params) + damping * v


@dataclass(frozen=True)
class LineSearchResult:
    """Outcome of :func:`backtracking_line_search`."""

    accepted: bool
    """A step was accepted (otherwise ``x`` is the start point)."""
    x: torch.Tensor
    """The accepted parameters (or the start point)."""
    step_frac: float
    """alpha^j of the accepted step (0 when none)."""
    loss: float
    """Loss at ``x``."""
    kl: float
    """Mean KL at ``x`` (0 at the start point)."""
    backtracks: int
    """Fractions tried."""


def backtracking_line_search(f: Callable[[torch.Tensor], tuple[float, float]], x0: torch.Tensor,
                             fullstep: torch.Tensor, *, loss0: float, expected_improve: float, max_kl: float,
                             backtrack_coef: float = 0.5, max_backtracks: int = 10,
                             accept_ratio: float = 0.1) -> LineSearchResult:
    """First x0 + alpha^j fullstep (j = 0..K-1) with loss below ``loss0``, actual/expected improvement
    >= ``accept_ratio`` and KL <= ``max_kl``; ``f(x) -> (loss, kl)``. Spinning Up's TRPO rule."""
    for j in range(max_backtracks):
        frac = backtrack_coef ** j
        x = x0 + frac * fullstep
        loss, kl = f(x)
        improve = loss0 - loss
        ratio_ok = expected_improve <= 0 or improve >= accept_ratio * frac * expected_improve
        if np.isfinite(loss) and np.isfinite(kl) and kl <= max_kl and improve > 0 and ratio_ok:
            return LineSearchResult(True, x, frac, float(loss), float(kl), j + 1)
    return LineSearchResult(False, x0.clone(), 0.0, float(loss0), 0.0, max_backtracks)


def fit_value(critic: nn.Module, x: torch.Tensor, returns: torch.Tensor, config: TRPOConfig,
              optimizer: torch.optim.Optimizer, rng: np.random.Generator, collective: Collective = Solo()) -> float:
    """Regress V(s) on the returns (MSE + L2 on weights); returns the final MSE. In a learner group each member
    computes its share of the rows (and of the L2 term) and the gradients are summed."""
    weights = [p for n, p in critic.named_parameters() if n.endswith("weight")]
    params = list(critic.parameters())

    def objective(rows: np.ndarray) -> torch.Tensor:
        idx = torch.as_tensor(rows[my_rows(len(rows), collective)], device=x.device)
        mse = share_mean((critic(x[idx]).squeeze(-1) - returns[idx]) ** 2, len(rows))
        return mse + config.vf_l2 / collective.world_size * sum((w ** 2).sum() for w in weights)

    def descend(rows: np.ndarray) -> torch.Tensor:
        optimizer.zero_grad()
        loss = objective(rows)
        loss.backward()
        return torch.tensor(reduce_gradients(params, collective, [loss])[0])

    everything = np.arange(len(x))

    if config.vf_optimizer == "lbfgs":
        # Each batch is a new objective: start L-BFGS afresh (as the seed's scipy fmin_l_bfgs_b call does).
        # torch keeps the curvature pairs and the last gradient across step() calls, which would pair this
        # batch's first gradient with the previous batch's last one.
        optimizer.state.clear()

        optimizer.step(lambda: descend(everything))
    else:
        n = len(x)
        for _ in range(config.vf_iters):
            order = rng.permutation(n)
            for s in range(0, n, config.vf_minibatch_size):
                descend(order[s:s + config.vf_minibatch_size])
                optimizer.step()
    with torch.no_grad():
        idx = torch.as_tensor(everything[my_rows(len(x), collective)], device=x.device)
        return reduce_scalars([share_mean((critic(x[idx]).squeeze(-1) - returns[idx]) ** 2, len(x))],
                              collective)[0]


class TRPO:
    """TRPO update on an :class:`ActorCritic`; ``update(batch) -> metrics`` like :class:`PPO`.

    The surrogate's "old" policy is the current one at the start of the update (the batch's
    behaviour log-probabilities differ only when the learner admitted lagged fragments). In a learner group
    (``collective``) every member holds the whole batch and computes its share of the rows: the surrogate's
    gradient, each Fisher-vector product and the line search's losses and KLs are summed over the group.
    """

    def __init__(self, policy: ActorCritic, config: TRPOConfig = TRPOConfig(), seed: int = 0,
                 collective: Collective = Solo()) -> None:
        self.policy = policy
        self.config = config
        self.collective = collective
        self.params = [p for n, p in policy.named_parameters() if not n.startswith("critic") and p.requires_grad]
        if config.vf_optimizer == "lbfgs":
            self.optimizer: torch.optim.Optimizer = torch.optim.LBFGS(
                policy.critic.parameters(), lr=1.0, max_iter=config.vf_iters, line_search_fn="strong_wolfe")
        else:
            self.optimizer = adam(policy.critic.parameters(), lr=config.vf_lr)
        self.rng = np.random.default_rng(seed)

    def update(self, batch: Batch) -> dict[str, float]:
        """One natural-gradient step under the KL bound, then the value fit."""
        cfg, pol, group = self.config, self.policy, self.collective
        x_all, device = pol.normalize(batch.obs), pol.device
        n = len(batch)
        adv = torch.as_tensor(batch.advantages, device=device)
        if cfg.normalize_advantages:                # over the whole batch, which every member holds
            adv = standardize_advantages(adv)
        mine = my_rows(n, group)
        x, acts, adv = x_all[mine], torch.as_tensor(batch.actions, device=device)[mine], adv[mine]
        with torch.no_grad():
            old_dist = pol.distribution(x)
            old_lp = pol.log_prob(old_dist, acts)

        def surrogate_loss() -> tuple[torch.Tensor, torch.distributions.Distribution]:
            dist = pol.distribution(x)
            ratio = torch.exp(pol.log_prob(dist, acts) - old_lp)
            return -share_mean(ratio * adv, n) - cfg.ent_coef * share_mean(pol.entropy(dist), n), dist

        def mean_kl(dist: torch.distributions.Distribution) -> torch.Tensor:
            kl = torch.distributions.kl_divergence(old_dist, dist)
            return share_mean(kl if pol.discrete else kl.sum(-1), n)

        local_loss, _ = surrogate_loss()
        g = flat_grad(local_loss, self.params)
        loss = torch.tensor(reduce_scalars([local_loss], group)[0])
        group.all_reduce_sum(g)
        kl_graph = mean_kl(pol.distribution(x))
        grad_kl = flat_grad(kl_graph, self.params, create_graph=True)

        def Fvp(v: torch.Tensor) -> torch.Tensor:
            fv = fisher_vector_product(kl_graph, self.params, v, grad_kl=grad_kl)
            group.all_reduce_sum(fv)
            return fv + cfg.damping * v

        stepdir = conjugate_gradient(Fvp, -g, cfg.cg_iters)
        shs = 0.5 * torch.dot(stepdir, Fvp(stepdir))
        x0 = flat_params(self.params)
        out: dict[str, float] = {"policy_loss": float(loss.detach()), "grad_norm": float(g.norm())}
        if not torch.isfinite(shs) or shs <= 0:
            accepted, kl, frac, backtracks = False, 0.0, 0.0, 0
        else:
            fullstep = stepdir * torch.sqrt(cfg.max_kl / shs)   # 0.5 s^T F s = max_kl
            expected = float(-torch.dot(g, fullstep))

            def evaluate(theta: torch.Tensor) -> tuple[float, float]:
                set_flat_params(self.params, theta)
                with torch.no_grad():
                    new_loss, new_dist = surrogate_loss()
                    summed = reduce_scalars([new_loss, mean_kl(new_dist)], group)
                    return summed[0], summed[1]

            res = backtracking_line_search(evaluate, x0, fullstep, loss0=float(loss.detach()),
                                           expected_improve=expected, max_kl=cfg.max_kl,
                                           backtrack_coef=cfg.backtrack_coef, max_backtracks=cfg.max_backtracks,
                                           accept_ratio=cfg.accept_ratio)
            set_flat_params(self.params, res.x)
            accepted, kl, frac, backtracks = res.accepted, res.kl, res.step_frac, res.backtracks
            out["expected_improve"] = expected
        with torch.no_grad():
            out["entropy"] = reduce_scalars([share_mean(pol.entropy(pol.distribution(x)), n)], group)[0]
        returns = torch.as_tensor(batch.returns, device=device)
        out["value_loss"] = fit_value(pol.critic, x_all, returns, cfg, self.optimizer, self.rng, group)
        out.update(policy_kl=kl, step_frac=frac, backtracks=float(backtracks), accepted=float(accepted))
        if not pol.discrete:
            out["log_std"] = float(pol.log_std.mean().item())
        return out
