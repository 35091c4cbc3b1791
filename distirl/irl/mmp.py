"""Maximum margin planning (Ratliff, Bagnell & Zinkevich 2006): subgradient descent on
``c(w) = lambda/2 ||w||^2 + max_mu (w^T F + l^T) mu - w^T F mu_E``,
where the max is loss-augmented planning (value iteration on reward ``w.phi(s) + l(s, a)``) and
mu are discounted state-action visitation counts; subgradient ``lambda w + F (mu* - mu_E)``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from distirl.envs.tabular_mdp import MDPError, TabularMDP
from distirl.irl.exact_mdp import greedy_policy, state_action_occupancy, value_iteration
from distirl.irl.problem import IRLProblem
from distirl.irl.result import IRLResult
from distirl.irl.tabular_demos import empirical_sa_visitation


@dataclass(frozen=True)
class MMPConfig:
    """Maximum margin planning settings."""

    iterations: int = 100
    """Subgradient steps."""
    lr: float = 1.0
    """Step size alpha_t = lr / sqrt(t)."""
    l2: float = 0.01
    """Regulariser lambda."""
    loss_scale: float = 1.0
    """Scale of the loss l(s, a) = 1 - pi_E(a|s) on visited states (0 elsewhere)."""

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise MDPError(f"mmp.iterations must be >= 1, got {self.iterations}")


def mmp_loss(n_states: int, n_actions: int, mu_E: np.ndarray, scale: float) -> np.ndarray:
    """Loss ``l(s, a) = scale * (1 - pi_E(a|s))`` where the expert visited s, 0 elsewhere."""
    visits = mu_E.sum(axis=1, keepdims=True)
    pi_E = np.divide(mu_E, visits, out=np.zeros_like(mu_E), where=visits > 0)
    return scale * np.where(visits > 0, 1.0 - pi_E, 0.0)


def loss_augmented_plan(mdp: TabularMDP, r: np.ndarray, loss: np.ndarray, horizon: int,
                        p0: np.ndarray) -> np.ndarray:
    """``argmax_mu (r + l)^T mu`` over visitation counts of deterministic policies: mu* (S, A)."""
    _, Q = value_iteration(mdp, r[:, None] + loss)
    return state_action_occupancy(mdp, greedy_policy(Q), horizon, p0)


class MaximumMarginPlanning:
    """MMP with state features, planning from the demonstrations' start distribution."""

    config_cls: ClassVar[type] = MMPConfig
    requires: ClassVar[frozenset[str]] = frozenset({"demos"})

    def __init__(self, cfg: MMPConfig) -> None:
        self.cfg = cfg

    def fit(self, problem: IRLProblem) -> IRLResult:
        """Learn weights w from the demonstrations; reward ``phi @ w``."""
        problem.require(self.requires, "maximum margin planning")
        mdp, cfg, demos = problem.mdp, self.cfg, problem.demos
        T = demos.states.shape[1]
        mu_E = empirical_sa_visitation(mdp.n_states, mdp.n_actions, demos, mdp.discount)
        p0 = np.bincount(demos.states[:, 0], minlength=mdp.n_states) / demos.n
        loss = mmp_loss(mdp.n_states, mdp.n_actions, mu_E, cfg.loss_scale)
        F = mdp.features
        f_E = mu_E.sum(axis=1) @ F
        w = np.zeros(mdp.n_features)
        best_w, best_c = w.copy(), np.inf
        history = []
        for it in range(1, cfg.iterations + 1):
            r = F @ w
            mu = loss_augmented_plan(mdp, r, loss, T, p0)
            c = 0.5 * cfg.l2 * float(w @ w) + float((r[:, None] + loss).ravel() @ mu.ravel()) - float(w @ f_E)
            if c < best_c:
                best_c, best_w = c, w.copy()
            g = cfg.l2 * w + mu.sum(axis=1) @ F - f_E
            history.append({"iteration": it, "objective": c, "subgrad_norm": float(np.linalg.norm(g))})
            w = w - cfg.lr / np.sqrt(it) * g
        return IRLResult(reward=F @ best_w, weights=best_w, history=tuple(history),
                         info={"best_objective": best_c})


__all__ = ["MMPConfig", "MaximumMarginPlanning", "loss_augmented_plan", "mmp_loss"]
