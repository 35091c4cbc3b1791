"""Policy iteration and value iteration on an exact tabular model.

Value iteration runs the shared loop of :mod:`distirl.bellman` on the model's dense lookahead.
Reference: Sutton & Barto (2018), sections 4.3 (policy iteration) and 4.4 (value iteration).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from distirl import bellman
from distirl.config import ConfigError
from distirl.tabular.exact import as_policy_matrix, greedy, policy_evaluation, q_from_v


@dataclass(frozen=True)
class DPConfig:
    """Settings of policy iteration and value iteration."""

    gamma: float = 1.0
    """Discount factor in (0, 1]; 1 is the game's own objective (episodes always end)."""
    tol: float = 1e-12
    """Value iteration stops when the largest value change is below this."""
    max_iterations: int = 10_000
    """Iteration cap for either method."""

    def __post_init__(self) -> None:
        if not 0.0 < self.gamma <= 1.0:
            raise ConfigError(f"gamma must be in (0, 1], got {self.gamma}")
        if self.tol <= 0:
            raise ConfigError(f"tol must be > 0, got {self.tol}")
        if self.max_iterations < 1:
            raise ConfigError(f"max_iterations must be >= 1, got {self.max_iterations}")


@dataclass(frozen=True)
class DPResult:
    """Outcome of a dynamic-programming solve."""

    v: np.ndarray
    """``(S,)`` state values of the returned policy (discounted by the config's gamma)."""
    q: np.ndarray
    """``(S, A)`` action values from ``v``."""
    policy: np.ndarray
    """``(S,)`` greedy deterministic policy."""
    iterations: int
    """Improvement steps (PI) or Bellman backups (VI) performed."""
    history: list[float] = field(default_factory=list)
    """Per iteration: PI, the number of changed actions; VI, the largest value change."""


#: called after each iteration with (iteration, values, greedy policy)
IterationCallback = Callable[[int, np.ndarray, np.ndarray], None]


def policy_iteration(
    model: Any,
    cfg: DPConfig = DPConfig(),
    initial_policy: np.ndarray | None = None,
    on_iteration: IterationCallback | None = None,
) -> DPResult:
    """Exact evaluation then greedy improvement until the policy is stable (S&B section 4.3)."""
    S, A = model.R.shape
    policy = np.full(S, A - 1, dtype=int) if initial_policy is None else np.asarray(initial_policy, dtype=int)
    history: list[float] = []
    for it in range(1, cfg.max_iterations + 1):
        pi = as_policy_matrix(policy, A)
        v = policy_evaluation(model.P, model.R, pi, cfg.gamma, getattr(model, "block_size", None))
        q = q_from_v(model.P, model.R, v, cfg.gamma)
        best = q.max(axis=1)
        # keep the current action unless another is strictly better (no cycling between ties)
        keep = q[np.arange(S), policy] >= best - 1e-12 * max(1.0, float(np.abs(best).max()))
        new = np.where(keep, policy, greedy(q))
        changed = int((new != policy).sum())
        history.append(float(changed))
        policy = new
        if on_iteration is not None:
            on_iteration(it, v, policy)
        if changed == 0:
            return DPResult(v=v, q=q, policy=policy, iterations=it, history=history)
    raise RuntimeError(f"policy iteration did not converge in {cfg.max_iterations} iterations")


def value_iteration(model: Any, cfg: DPConfig = DPConfig(), on_iteration: IterationCallback | None = None) -> DPResult:
    """Repeated Bellman optimality backups until the change is below ``tol`` (S&B section 4.4)."""

    def lookahead(v: np.ndarray) -> np.ndarray:
        return q_from_v(model.P, model.R, v, cfg.gamma)

    callback = None if on_iteration is None else (lambda it, v: on_iteration(it, v, greedy(lookahead(v))))
    res = bellman.value_iteration(lookahead, model.R.shape[0], tol=cfg.tol, max_iterations=cfg.max_iterations,
                                  on_iteration=callback)
    if not res.converged:
        raise RuntimeError(f"value iteration did not reach tol {cfg.tol} in {cfg.max_iterations} iterations")
    return DPResult(v=res.v, q=res.q, policy=greedy(res.q), iterations=res.iterations, history=list(res.history))
