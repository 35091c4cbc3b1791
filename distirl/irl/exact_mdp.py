"""Exact planning on a known tabular MDP: value iteration, policy evaluation, occupancies,
feature expectations.

Rewards are over states, ``r[s]`` (received in state s), unless a function says ``(S, A)``.
References: Sutton & Barto (2018) ch. 4; Abbeel & Ng (2004) for feature expectations.
"""
from __future__ import annotations

import numpy as np

from distirl import bellman
from distirl.envs.tabular_mdp import MDPError, TabularMDP


def _sa_reward(mdp: TabularMDP, r: np.ndarray) -> np.ndarray:
    r = np.asarray(r, dtype=np.float64)
    if r.shape == (mdp.n_states,):
        return np.repeat(r[:, None], mdp.n_actions, axis=1)
    if r.shape == (mdp.n_states, mdp.n_actions):
        return r
    raise MDPError(f"array 'reward' must have shape (S,) or (S, A) = ({mdp.n_states}, {mdp.n_actions}), "
                   f"got {r.shape}")


def q_values(mdp: TabularMDP, r: np.ndarray, V: np.ndarray) -> np.ndarray:
    """``Q(s, a) = r(s, a) + gamma * sum_s' P(s'|s, a) V(s')``, shape (S, A)."""
    PV = (mdp.P_sparse() @ V).reshape(mdp.n_states, mdp.n_actions)
    return _sa_reward(mdp, r) + mdp.discount * PV


def value_iteration(mdp: TabularMDP, r: np.ndarray, *, tol: float = 1e-10,
                    max_iter: int = 100_000) -> tuple[np.ndarray, np.ndarray]:
    """Optimal ``V*`` and ``Q*`` for reward ``r`` (S,) or (S, A) under the discount (:mod:`distirl.bellman`)."""
    res = bellman.value_iteration(lambda V: q_values(mdp, r, V), mdp.n_states, tol=tol, max_iterations=max_iter)
    return res.v, res.q


def greedy_policy(Q: np.ndarray, *, tie_tol: float = 1e-9) -> np.ndarray:
    """Deterministic policy as a one-hot (S, A) matrix; ties break to the lowest action index."""
    best = np.argmax(Q >= Q.max(axis=1, keepdims=True) - tie_tol, axis=1)
    pi = np.zeros_like(Q)
    pi[np.arange(Q.shape[0]), best] = 1.0
    return pi


def optimal_policy(mdp: TabularMDP, r: np.ndarray) -> np.ndarray:
    """Greedy policy (S, A) of the optimal Q for reward ``r``."""
    return greedy_policy(value_iteration(mdp, r)[1])


def policy_transition(mdp: TabularMDP, pi: np.ndarray) -> np.ndarray:
    """``P_pi[s, s'] = sum_a pi(a|s) P(s'|s, a)``, shape (S, S)."""
    return np.einsum("sa,sak->sk", pi, mdp.P)


def policy_value(mdp: TabularMDP, pi: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Exact ``V^pi`` solving ``(I - gamma P_pi) V = r_pi``."""
    r_pi = (pi * _sa_reward(mdp, r)).sum(axis=1)
    A = np.eye(mdp.n_states) - mdp.discount * policy_transition(mdp, pi)
    return np.linalg.solve(A, r_pi)


def state_occupancy(mdp: TabularMDP, pi: np.ndarray, horizon: int | None = None,
                    p0: np.ndarray | None = None) -> np.ndarray:
    """Discounted state visitation ``d = sum_{t<T} gamma^t p(s_t = s)`` from p0, shape (S,).

    ``horizon=None`` sums to infinity (a linear solve); otherwise the first T steps exactly.
    """
    start = mdp.p0 if p0 is None else np.asarray(p0, dtype=np.float64)
    P_pi = policy_transition(mdp, pi)
    if horizon is None:
        return np.linalg.solve(np.eye(mdp.n_states) - mdp.discount * P_pi.T, start)
    d, total = start.copy(), np.zeros(mdp.n_states)
    for t in range(horizon):
        total += mdp.discount ** t * d
        d = d @ P_pi
    return total


def state_action_occupancy(mdp: TabularMDP, pi: np.ndarray, horizon: int | None = None,
                           p0: np.ndarray | None = None) -> np.ndarray:
    """Discounted state-action visitation ``mu(s, a) = d(s) pi(a|s)`` (Ratliff et al. 2006)."""
    return state_occupancy(mdp, pi, horizon, p0)[:, None] * pi


def feature_expectations(mdp: TabularMDP, pi: np.ndarray, features: np.ndarray | None = None,
                         horizon: int | None = None) -> np.ndarray:
    """``mu(pi) = E[sum_t gamma^t phi(s_t) | pi]`` exactly (Abbeel & Ng 2004, eq. 3)."""
    phi = mdp.features if features is None else features
    return state_occupancy(mdp, pi, horizon) @ phi


def expected_value(mdp: TabularMDP, pi: np.ndarray, r: np.ndarray) -> float:
    """``E_{s0 ~ p0}[V^pi(s0)]`` for reward ``r``."""
    return float(mdp.p0 @ policy_value(mdp, pi, r))
