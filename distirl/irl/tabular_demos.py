"""Expert demonstrations on a tabular MDP: expert policies, sampling trajectories from a policy, and
their empirical statistics (feature counts, visitation). The data type is
:class:`distirl.types.TabularDemonstrations`."""
from __future__ import annotations

import numpy as np

from distirl.envs.tabular_mdp import MDPError, TabularMDP
from distirl.irl.exact_mdp import greedy_policy, value_iteration
from distirl.types import TabularDemonstrations


def boltzmann_policy(Q: np.ndarray, beta: float) -> np.ndarray:
    """``pi(a|s) proportional to exp(beta Q(s, a))``, shape (S, A)."""
    z = beta * (Q - Q.max(axis=1, keepdims=True))
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


def expert_policy(mdp: TabularMDP, r: np.ndarray, *, kind: str = "optimal", beta: float = 10.0) -> np.ndarray:
    """Expert under reward ``r``: greedy optimal or Boltzmann-rational in the optimal Q."""
    _, Q = value_iteration(mdp, r)
    if kind == "optimal":
        return greedy_policy(Q)
    if kind == "boltzmann":
        return boltzmann_policy(Q, beta)
    raise MDPError(f"expert kind must be 'optimal' or 'boltzmann', got {kind!r}")


def sample_trajectories(mdp: TabularMDP, pi: np.ndarray, n: int, length: int, rng: np.random.Generator, *,
                        start: np.ndarray | None = None) -> TabularDemonstrations:
    """Roll ``n`` trajectories of ``length`` steps from p0 under policy ``pi`` (vectorised over n).

    ``pi`` is stationary (S, A) or time-indexed (T, S, A) with ``T >= length`` (step t acts with ``pi[t]``);
    ``start`` (n,), where given, holds the initial states instead of draws from p0.
    """
    S, A = mdp.n_states, mdp.n_actions
    pi = np.asarray(pi)
    if pi.shape[-2:] != (S, A) or pi.ndim not in (2, 3) or (pi.ndim == 3 and pi.shape[0] < length):
        raise MDPError(f"array 'pi' must have shape (S, A) = ({S}, {A}) or (T >= {length}, S, A), got {pi.shape}")
    cum_pi = np.cumsum(pi, axis=-1)
    cum_P = np.cumsum(mdp.P, axis=2)
    states = np.zeros((n, length), dtype=np.int64)
    actions = np.zeros((n, length), dtype=np.int64)
    if start is None:
        s = np.minimum(np.searchsorted(np.cumsum(mdp.p0), rng.random(n), side="right"), S - 1)
    else:
        s = np.asarray(start, dtype=np.int64)
        if s.shape != (n,) or s.min(initial=0) < 0 or s.max(initial=0) >= S:
            raise MDPError(f"array 'start' must hold {n} state indices in [0, {S}), got shape {s.shape}")
    for t in range(length):
        cum_pi_t = cum_pi if cum_pi.ndim == 2 else cum_pi[t]
        a = np.minimum((cum_pi_t[s] < rng.random(n)[:, None]).sum(axis=1), A - 1)
        states[:, t], actions[:, t] = s, a
        s = np.minimum((cum_P[s, a] < rng.random(n)[:, None]).sum(axis=1), S - 1)
    return TabularDemonstrations(states=states, actions=actions)


def feature_counts(features: np.ndarray, states: np.ndarray, discount: float = 1.0) -> np.ndarray:
    """Mean over trajectories of ``sum_t discount^t phi(s_t)`` (Ziebart's f-tilde; Abbeel's mu_E)."""
    T = states.shape[1]
    w = discount ** np.arange(T)
    return np.einsum("t,mtk->k", w, features[states]) / states.shape[0]


def empirical_svf(n_states: int, states: np.ndarray, discount: float = 1.0) -> np.ndarray:
    """Mean over trajectories of ``sum_t discount^t [s_t = s]``, shape (S,)."""
    T = states.shape[1]
    w = np.broadcast_to(discount ** np.arange(T), states.shape)
    return np.bincount(states.ravel(), weights=w.ravel(), minlength=n_states) / states.shape[0]


def empirical_sa_visitation(n_states: int, n_actions: int, demos: TabularDemonstrations,
                            discount: float = 1.0) -> np.ndarray:
    """Mean over trajectories of ``sum_t discount^t [s_t = s, a_t = a]``, shape (S, A)."""
    T = demos.states.shape[1]
    w = np.broadcast_to(discount ** np.arange(T), demos.states.shape)
    idx = (demos.states * n_actions + demos.actions).ravel()
    counts = np.bincount(idx, weights=w.ravel(), minlength=n_states * n_actions)
    return counts.reshape(n_states, n_actions) / demos.n
