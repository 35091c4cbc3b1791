"""Apprenticeship learning via IRL (Abbeel & Ng 2004): max-margin (QP) and projection variants.

The loop, :func:`apprenticeship_loop`, takes the RL step and the feature-expectation estimate as
callables; :class:`ApprenticeshipLearning` runs it on an :class:`~distirl.irl.problem.IRLProblem` with
exact value iteration as the RL step and, per problem, exact or sampled (Monte Carlo) feature expectations.
Infeasible QPs are results: with ``on_infeasible='stop'`` the loop ends and reports the status and
constraint set; with ``'drop_oldest'`` the oldest learner constraint is dropped and the drop logged
(the seed's behaviour, made explicit).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from distirl.envs.tabular_mdp import MDPError
from distirl.irl.convex import SolverResult, solve
from distirl.irl.exact_mdp import feature_expectations, optimal_policy
from distirl.irl.problem import IRLProblem
from distirl.irl.result import IRLResult
from distirl.irl.tabular_demos import feature_counts


@dataclass(frozen=True)
class APPConfig:
    """Apprenticeship learning settings."""

    method: Literal["projection", "max_margin"] = "projection"
    """Abbeel & Ng's projection method or max-margin QP."""
    qp: Literal["unit_norm", "svm"] = "unit_norm"
    """Max-margin form: 'unit_norm' max t s.t. w.(mu_E - mu_j) >= t, ||w||_2 <= 1 (the paper);
    'svm' min ||w|| s.t. w.(mu_E - mu_j) >= 2 (the seed's form; infeasible once mu_E is inside the hull)."""
    epsilon: float = 1e-3
    """Stop when the margin t = ||mu_E - mu_bar|| (projection) or the QP's t is <= epsilon."""
    max_iterations: int = 50
    """Upper bound on RL steps."""
    on_infeasible: Literal["stop", "drop_oldest"] = "stop"
    """What to do when the QP is not solved."""
    seed: int = 0
    """Seed of the random initial policy pi^(0)."""
    patience: int = 5
    """Stop with status 'stalled' after this many iterations without the margin t decreasing
    (the RL step keeps returning policies already in the set); 0 disables."""
    expert_mu: Literal["exact", "demos"] = "exact"
    """Expert feature expectations mu_E: 'exact' from the expert's policy where the problem has it
    (infinite horizon, learners' mu exact too), else from the demonstrations over their length."""

    def __post_init__(self) -> None:
        if self.epsilon <= 0:
            raise MDPError(f"app.epsilon must be > 0, got {self.epsilon}")
        if self.max_iterations < 1:
            raise MDPError(f"app.max_iterations must be >= 1, got {self.max_iterations}")


def max_margin_qp(mu_E: np.ndarray, mus: list[np.ndarray], form: str = "unit_norm") -> SolverResult:
    """Step 2 of Abbeel & Ng: ``max_{||w||<=1} min_j w.(mu_E - mu_j)`` as a cvxpy problem.

    Returns the weights in ``x`` and the margin in ``extra['t']``.
    """
    import cvxpy as cp

    k = mu_E.shape[0]
    w = cp.Variable(k)
    diffs = np.stack([mu_E - m for m in mus])
    if form == "unit_norm":
        t = cp.Variable()
        cons = [diffs @ w >= t, cp.norm(w, 2) <= 1]
        desc = [f"w.(mu_E - mu_{j}) >= t" for j in range(len(mus))] + ["||w||_2 <= 1"]
        res = solve(cp.Problem(cp.Maximize(t), cons), w, desc, {"t": t})
        if res.ok:
            res.extra["t"] = float(res.extra["t"])
        return res
    if form == "svm":
        cons = [diffs @ w >= 2]
        desc = [f"w.(mu_E - mu_{j}) >= 2" for j in range(len(mus))]
        res = solve(cp.Problem(cp.Minimize(cp.norm(w, 2)), cons), w, desc)
        if res.ok:
            norm = float(np.linalg.norm(res.x))
            res = SolverResult(status=res.status, value=res.value, x=res.x, constraints=res.constraints,
                               extra={"t": float(np.min(diffs @ res.x)) / norm if norm > 0 else 0.0})
        return res
    raise MDPError(f"app.qp must be 'unit_norm' or 'svm', got {form!r}")


def projection_step(mu_E: np.ndarray, mu_bar: np.ndarray, mu_i: np.ndarray) -> np.ndarray:
    """Orthogonal projection of mu_E onto the line through mu_bar and mu_i (Abbeel & Ng, sec. 3.1)."""
    d = mu_i - mu_bar
    denom = float(d @ d)
    if denom == 0.0:
        return mu_bar
    return mu_bar + (float(d @ (mu_E - mu_bar)) / denom) * d


def mixture_weights(mu_E: np.ndarray, mus: list[np.ndarray]) -> SolverResult:
    """``min ||mu_E - sum_i lambda_i mu_i||`` over the simplex: the policy mixture that matches best."""
    import cvxpy as cp

    M = np.stack(mus, axis=1)
    lam = cp.Variable(M.shape[1])
    cons = [lam >= 0, cp.sum(lam) == 1]
    return solve(cp.Problem(cp.Minimize(cp.norm(mu_E - M @ lam, 2)), cons), lam,
                 ["lambda >= 0", "sum(lambda) == 1"])


def apprenticeship_loop(cfg: APPConfig, mu_E: np.ndarray, features: np.ndarray, *,
                        rl_step: Callable[[np.ndarray], np.ndarray], mu_of: Callable[[np.ndarray], np.ndarray],
                        initial_policy: Callable[[np.random.Generator], np.ndarray]) -> IRLResult:
    """Abbeel & Ng's loop from expert feature expectations ``mu_E`` (K,): alternate a weight step and an RL
    step (weights w -> policy (S, A)) until the margin is small, measuring each policy with ``mu_of``.

    The reward is ``features @ w`` of the last weights; ``policy`` is the learner closest to mu_E.
    """
    mu = mu_of
    rng = np.random.default_rng(cfg.seed)
    policies = [initial_policy(rng)]
    mus = [mu(policies[0])]
    active = [0]  # indices of learners in the QP's constraint set
    mu_bar = mus[0]
    history: list[dict] = []
    status, w, t = "max_iterations", np.zeros_like(mu_E), float("inf")
    dropped: list[int] = []
    best_t, since_best = float("inf"), 0
    for i in range(1, cfg.max_iterations + 1):
        if cfg.method == "projection":
            if i > 1:
                mu_bar = projection_step(mu_E, mu_bar, mus[-1])
            w = mu_E - mu_bar
            t = float(np.linalg.norm(w))
        else:
            res = max_margin_qp(mu_E, [mus[j] for j in active], cfg.qp)
            while not res.ok and cfg.on_infeasible == "drop_oldest" and len(active) > 1:
                dropped.append(active.pop(0))
                history.append({"iteration": i, "event": "dropped_oldest", "dropped": dropped[-1],
                                "status": res.status})
                res = max_margin_qp(mu_E, [mus[j] for j in active], cfg.qp)
            if not res.ok:
                status = res.status
                history.append({"iteration": i, "status": res.status, "constraints": list(res.constraints)})
                break
            w, t = res.x, float(res.extra["t"])
        history.append({"iteration": i, "t": t, "w_norm": float(np.linalg.norm(w))})
        if t <= cfg.epsilon:
            status = "converged"
            break
        if not np.isfinite(best_t) or t < best_t - 1e-9 * max(1.0, abs(best_t)):
            best_t, since_best = t, 0
        else:
            since_best += 1
            if cfg.patience and since_best >= cfg.patience:
                status = "stalled"
                break
        policies.append(rl_step(w))
        mus.append(mu(policies[-1]))
        active.append(len(mus) - 1)
    mix = mixture_weights(mu_E, mus)
    lam = mix.x if mix.ok else None
    match = float(np.linalg.norm(mu_E - np.stack(mus, 1) @ lam)) if lam is not None else float("nan")
    closest = int(np.argmin([np.linalg.norm(mu_E - m) for m in mus]))
    reward = features @ w
    info = {"iterations": len(history), "rl_steps": len(mus) - 1, "t": t, "status": status,
            "feature_match_error": match, "mixture_weights": lam, "mixture_status": mix.status,
            "closest_learner": closest, "closest_error": float(np.linalg.norm(mu_E - mus[closest])),
            "policies": policies, "mus": mus, "dropped": dropped}
    summary = {"iterations": len(history), "rl_steps": len(mus) - 1, "t": t, "feature_match_error": match}
    return IRLResult(reward=reward, weights=w, history=tuple(history), status=status, policy=policies[closest],
                     summary=summary, info=info)


class ApprenticeshipLearning:
    """Apprenticeship learning on a known tabular MDP: value iteration as the RL step."""

    config_cls: ClassVar[type] = APPConfig
    requires: ClassVar[frozenset[str]] = frozenset()

    def __init__(self, cfg: APPConfig) -> None:
        self.cfg = cfg

    def fit(self, problem: IRLProblem) -> IRLResult:
        """Match the expert's feature expectations (exact or from the demonstrations, per ``expert_mu``)."""
        mdp = problem.mdp
        if self.cfg.expert_mu == "exact" and problem.expert_policy is not None:
            mu_E, horizon = feature_expectations(mdp, problem.expert_policy), None
        else:
            problem.require(("demos",), "apprenticeship learning without the expert's policy")
            mu_E, horizon = feature_counts(mdp.features, problem.demos.states, mdp.discount), problem.demos.length
        mu = problem.feature_expectations or (lambda pi: feature_expectations(mdp, pi, horizon=horizon))
        S, A = mdp.n_states, mdp.n_actions
        return apprenticeship_loop(
            self.cfg, mu_E, mdp.features, rl_step=lambda w: optimal_policy(mdp, mdp.features @ w),
            mu_of=mu, initial_policy=lambda rng: np.eye(A)[rng.integers(A, size=S)])
