"""Linear IRL, finite states and known model (Ng & Russell 2000, sec. 3): an LP with an L1 penalty.

Given the expert's policy a1(s), find R maximising
``sum_s min_{a != a1} (P_a1(s) - P_a(s)) (I - gamma P_a1)^{-1} R  -  lambda ||R||_1``
subject to ``(P_a1 - P_a)(I - gamma P_a1)^{-1} R >= 0`` for every a != a1 and ``|R_i| <= R_max``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from distirl.envs.tabular_mdp import MDPError, TabularMDP
from distirl.irl.convex import SolverResult, solve
from distirl.irl.problem import IRLProblem
from distirl.irl.result import IRLResult


@dataclass(frozen=True)
class LinearIRLConfig:
    """Ng & Russell's LP settings."""

    l1: float = 0.5
    """Penalty coefficient lambda on ||R||_1."""
    r_max: float = 1.0
    """Bound R_max on |R(s)|."""

    def __post_init__(self) -> None:
        if self.l1 < 0:
            raise MDPError(f"linear.l1 must be >= 0, got {self.l1}")
        if self.r_max <= 0:
            raise MDPError(f"linear.r_max must be > 0, got {self.r_max}")


def ng_russell_margins(mdp: TabularMDP, a1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``(P_a1(s) - P_a(s)) (I - gamma P_a1)^{-1}`` for every (s, a != a1(s)): (G, state index)."""
    S, A = mdp.n_states, mdp.n_actions
    a1 = np.asarray(a1, dtype=np.int64)
    if a1.shape != (S,) or np.any((a1 < 0) | (a1 >= A)):
        raise MDPError(f"array 'policy' must hold one action in [0, {A}) per state, shape ({S},)")
    P_a1 = mdp.P[np.arange(S), a1]
    inv = np.linalg.inv(np.eye(S) - mdp.discount * P_a1)
    rows, owners = [], []
    for a in range(A):
        mask = a1 != a
        diff = (P_a1 - mdp.P[:, a]) @ inv
        rows.append(diff[mask])
        owners.append(np.nonzero(mask)[0])
    return np.concatenate(rows), np.concatenate(owners)


def linear_irl_lp(mdp: TabularMDP, a1: np.ndarray, cfg: LinearIRLConfig) -> SolverResult:
    """Solve the LP; the reward is ``x`` (S,)."""
    import cvxpy as cp

    S = mdp.n_states
    G, owner = ng_russell_margins(mdp, a1)
    R = cp.Variable(S)
    t = cp.Variable(S)
    u = cp.Variable(S)
    margins = G @ R
    cons = [margins >= 0, t[owner] <= margins, -u <= R, R <= u, cp.abs(R) <= cfg.r_max]
    desc = [f"(P_a1 - P_a)(I - gamma P_a1)^-1 R >= 0 for {G.shape[0]} (s, a != a1) pairs",
            "t_s <= each margin of state s", "-u <= R <= u", f"|R| <= {cfg.r_max}"]
    problem = cp.Problem(cp.Maximize(cp.sum(t) - cfg.l1 * cp.sum(u)), cons)
    return solve(problem, R, desc)


class LinearIRL:
    """Ng & Russell's finite-state LP as a plain object; the expert policy is known (as in the paper)."""

    config_cls: ClassVar[type] = LinearIRLConfig
    requires: ClassVar[frozenset[str]] = frozenset({"expert_policy"})

    def __init__(self, cfg: LinearIRLConfig) -> None:
        self.cfg = cfg

    def fit(self, problem: IRLProblem) -> IRLResult:
        """Learn a state reward from the expert's policy, taken greedily as ``a1(s) = argmax_a pi_E(a|s)``."""
        problem.require(self.requires, "linear IRL")
        mdp = problem.mdp
        res = linear_irl_lp(mdp, problem.expert_policy.argmax(axis=1), self.cfg)
        reward = res.x if res.ok else np.zeros(mdp.n_states)
        return IRLResult(reward=reward, weights=None,
                         history=({"status": res.status, "objective": res.value},),
                         status="ok" if res.ok else res.status,
                         summary={"n_demos": 0, "expert_policy_known": True},
                         info={"solver": res.status, "constraints": list(res.constraints)})
