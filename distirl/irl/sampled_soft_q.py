"""Entropy-regularised RL on a finite MDP without its transition model: finite-horizon soft Q-iteration whose
expectation over next states is the mean over a replay buffer of sampled transitions ``(s, a, s')``.

The soft Bellman backup (Ziebart 2010, ch. 6; Haarnoja et al. 2017, 'Reinforcement Learning with Deep
Energy-Based Policies', eq. 3, temperature 1) over a horizon of T states with reward ``r(s)``:
``Q_t(s, a) = r(s) + E_{s' ~ p(.|s, a)} V_{t+1}(s')``, ``V_t(s) = log sum_a exp Q_t(s, a)``, ``V_T = 0``,
``pi_t(a|s) = exp(Q_t(s, a) - V_t(s))``; the policy maximises ``E[sum_t r(s_t)] + H(pi)``. Here
``E_{s'}`` is replaced by the sample mean over the buffer's transitions from ``(s, a)`` (fitted Q-iteration,
Ernst et al. 2005, with the soft backup); a pair never sampled backs up ``V_{t+1}(s)``.
"""
from __future__ import annotations

import numpy as np

from distirl.envs.tabular_mdp import MDPError


class TransitionBuffer:
    """First-in first-out store of sampled transitions ``(s, a, s')`` of one finite MDP."""

    def __init__(self, *, n_states: int, n_actions: int, capacity: int) -> None:
        if capacity < 1:
            raise MDPError(f"transition buffer capacity must be >= 1, got {capacity}")
        self.n_states, self.n_actions, self.capacity = n_states, n_actions, capacity
        self._sa = np.zeros(capacity, dtype=np.int64)
        self._next = np.zeros(capacity, dtype=np.int64)
        self._size = 0
        self._head = 0

    def __len__(self) -> int:
        return self._size

    def add(self, states: np.ndarray, actions: np.ndarray) -> int:
        """Store the transitions ``(s_t, a_t, s_{t+1})`` of (M, T) trajectories; returns how many they hold (the
        newest ``capacity`` are kept)."""
        n = states.shape[0] * (states.shape[1] - 1)
        sa = (states[:, :-1] * self.n_actions + actions[:, :-1]).ravel()[-self.capacity:]
        nxt = states[:, 1:].ravel()[-self.capacity:]
        idx = (self._head + np.arange(sa.size)) % self.capacity
        self._sa[idx], self._next[idx] = sa, nxt
        self._head = int((self._head + sa.size) % self.capacity)
        self._size = min(self.capacity, self._size + sa.size)
        return int(n)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(N,) flat ``s * A + a`` indices and (N,) next states of the stored transitions."""
        return self._sa[:self._size], self._next[:self._size]


def soft_q_iteration(r: np.ndarray, sa: np.ndarray, s_next: np.ndarray, *, n_actions: int, horizon: int,
                     Q_prev: np.ndarray | None = None, step: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Backward soft Q-iteration over ``horizon`` steps from sampled transitions: (Q (T, S, A), pi (T, S, A)).

    ``sa`` (N,) holds ``s * A + a`` and ``s_next`` (N,) the sampled next states. With ``Q_prev`` and ``step``
    < 1 each table moves a fraction ``step`` towards its backup: ``Q_t <- Q_t + step (backup_t - Q_t)``.
    """
    r = np.asarray(r, dtype=np.float64)
    S, A, T = r.shape[0], n_actions, horizon
    if not 0.0 < step <= 1.0:
        raise MDPError(f"soft Q step must lie in (0, 1], got {step}")
    n_sa = np.bincount(sa, minlength=S * A).astype(np.float64).reshape(S, A)
    seen = n_sa > 0
    Q = np.zeros((T, S, A)) if Q_prev is None else np.array(Q_prev, dtype=np.float64)
    if Q.shape != (T, S, A):
        raise MDPError(f"array 'Q_prev' must have shape (T, S, A) = ({T}, {S}, {A}), got {Q.shape}")
    V_next = np.zeros(S)
    for t in range(T - 1, -1, -1):
        if t == T - 1:
            cont = np.zeros((S, A))
        else:
            mean = np.bincount(sa, weights=V_next[s_next], minlength=S * A).reshape(S, A)
            cont = np.where(seen, mean / np.maximum(n_sa, 1.0), V_next[:, None])
        backup = r[:, None] + cont
        Q[t] = backup if (Q_prev is None or step == 1.0) else Q[t] + step * (backup - Q[t])
        m = Q[t].max(axis=1)
        V_next = m + np.log(np.exp(Q[t] - m[:, None]).sum(axis=1))
    V = np.log(np.exp(Q - Q.max(axis=2, keepdims=True)).sum(axis=2)) + Q.max(axis=2)
    return Q, np.exp(Q - V[..., None])


def policy_entropy(pi: np.ndarray, states: np.ndarray) -> float:
    """Mean entropy of ``pi_t(.|s_t)`` (T, S, A) along (M, T) trajectories, in nats."""
    T = states.shape[1]
    p = pi[np.arange(T)[None, :], states]
    return float(-(p * np.log(np.clip(p, 1e-300, None))).sum(axis=-1).mean())
