"""A finite Markov decision process with known dynamics, for tabular planning and inverse RL.

``TabularMDP`` holds ``P[s, a, s']``, state features ``phi[s, k]``, a discount, a horizon and the
initial-state distribution; construction validates every array and names the offending index.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

ROW_TOL = 1e-6


class MDPError(ValueError):
    """A malformed MDP or trajectory array; the message names the array and the offending index."""


def _first_bad(mask: np.ndarray) -> tuple[int, ...]:
    return tuple(int(i) for i in np.argwhere(mask)[0])


@dataclass(frozen=True)
class TabularMDP:
    """Finite MDP ``(S, A, P, phi, gamma, T, p0)``; the reward is supplied separately."""

    P: np.ndarray
    """Transition probabilities, shape (S, A, S): ``P[s, a, s'] = p(s' | s, a)``; rows sum to 1."""
    features: np.ndarray
    """State features phi, shape (S, K)."""
    discount: float
    """Discount gamma in [0, 1)."""
    horizon: int
    """Trajectory length T (number of states per trajectory) for finite-horizon methods, >= 1."""
    p0: np.ndarray
    """Initial-state distribution, shape (S,), sums to 1."""
    true_reward: np.ndarray | None = None
    """Hidden true reward over states, shape (S,), or None when unknown."""
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        P = np.asarray(self.P, dtype=np.float64)
        if P.ndim != 3 or P.shape[0] != P.shape[2]:
            raise MDPError(f"array 'P' must have shape (S, A, S), got {P.shape}")
        S, A, _ = P.shape
        if S < 1 or A < 1:
            raise MDPError(f"array 'P' needs at least one state and one action, got {P.shape}")
        if not np.all(np.isfinite(P)):
            raise MDPError(f"array 'P' has a non-finite entry at index {_first_bad(~np.isfinite(P))}")
        if np.any(P < 0):
            raise MDPError(f"array 'P' has a negative probability at index {_first_bad(P < 0)}")
        rows = P.sum(axis=2)
        bad = np.abs(rows - 1.0) > ROW_TOL
        if np.any(bad):
            s, a = _first_bad(bad)
            raise MDPError(f"array 'P': row P[{s}, {a}, :] sums to {rows[s, a]:.9g}, not 1")
        phi = np.asarray(self.features, dtype=np.float64)
        if phi.ndim != 2 or phi.shape[0] != S:
            raise MDPError(f"array 'features' must have shape (S={S}, K), got {phi.shape}")
        if not np.all(np.isfinite(phi)):
            raise MDPError(f"array 'features' has a non-finite entry at index {_first_bad(~np.isfinite(phi))}")
        if not 0.0 <= float(self.discount) < 1.0:
            raise MDPError(f"discount must lie in [0, 1), got {self.discount}")
        if int(self.horizon) < 1:
            raise MDPError(f"horizon must be >= 1, got {self.horizon}")
        p0 = np.asarray(self.p0, dtype=np.float64)
        if p0.shape != (S,):
            raise MDPError(f"array 'p0' must have shape (S={S},), got {p0.shape}")
        if np.any(p0 < 0):
            raise MDPError(f"array 'p0' has a negative entry at index {_first_bad(p0 < 0)}")
        if abs(p0.sum() - 1.0) > ROW_TOL:
            raise MDPError(f"array 'p0' sums to {p0.sum():.9g}, not 1")
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "features", phi)
        object.__setattr__(self, "p0", p0)
        object.__setattr__(self, "discount", float(self.discount))
        object.__setattr__(self, "horizon", int(self.horizon))
        if self.true_reward is not None:
            r = np.asarray(self.true_reward, dtype=np.float64)
            if r.shape != (S,):
                raise MDPError(f"array 'true_reward' must have shape (S={S},), got {r.shape}")
            object.__setattr__(self, "true_reward", r)

    @property
    def n_states(self) -> int:
        """Number of states S."""
        return self.P.shape[0]

    @property
    def n_actions(self) -> int:
        """Number of actions A."""
        return self.P.shape[1]

    @property
    def n_features(self) -> int:
        """Feature width K."""
        return self.features.shape[1]

    def P_sparse(self) -> Any:
        """``P`` as a CSR matrix of shape (S * A, S), row ``s * A + a`` (built once)."""
        if "P_sparse" not in self._cache:
            import scipy.sparse as sp

            self._cache["P_sparse"] = sp.csr_matrix(self.P.reshape(-1, self.n_states))
        return self._cache["P_sparse"]

    def successors(self) -> list[list[list[tuple[int, float]]]]:
        """Plain lists ``succ[s][a] = [(s', p), ...]`` of the nonzero transitions (built once)."""
        if "succ" not in self._cache:
            succ = []
            for s in range(self.n_states):
                row = []
                for a in range(self.n_actions):
                    nz = np.nonzero(self.P[s, a])[0]
                    row.append([(int(k), float(self.P[s, a, k])) for k in nz])
                succ.append(row)
            self._cache["succ"] = succ
        return self._cache["succ"]

    def reward_from_weights(self, w: np.ndarray) -> np.ndarray:
        """State reward ``r = phi @ w`` for a weight vector of width K."""
        w = np.asarray(w, dtype=np.float64)
        if w.shape != (self.n_features,):
            raise MDPError(f"array 'w' must have shape (K={self.n_features},), got {w.shape}")
        return self.features @ w

    def save(self, path: str) -> None:
        """Write ``P, features, true_reward, discount, horizon, p0`` to an ``.npz`` file."""
        r = self.true_reward if self.true_reward is not None else np.full(self.n_states, np.nan)
        np.savez_compressed(path, P=self.P, features=self.features, true_reward=r,
                            discount=self.discount, horizon=self.horizon, p0=self.p0)

    @classmethod
    def load(cls, path: str) -> TabularMDP:
        """Read an MDP written by :meth:`save`."""
        with np.load(path) as z:
            r = z["true_reward"]
            return cls(P=z["P"], features=z["features"], discount=float(z["discount"]),
                       horizon=int(z["horizon"]), p0=z["p0"],
                       true_reward=None if np.all(np.isnan(r)) else r)


def validate_trajectories(mdp: TabularMDP, states: np.ndarray, actions: np.ndarray | None = None,
                          *, name: str = "states") -> tuple[np.ndarray, np.ndarray | None]:
    """Check integer trajectory arrays of shape (M, T) against the MDP; return them as int64."""
    s = np.asarray(states)
    if s.ndim != 2:
        raise MDPError(f"array '{name}' must have shape (M, T), got {s.shape}")
    if not np.issubdtype(s.dtype, np.integer):
        if not np.all(np.isfinite(s)) or np.any(s != np.round(s)):
            raise MDPError(f"array '{name}' must hold integer state indices")
    s = s.astype(np.int64)
    bad = (s < 0) | (s >= mdp.n_states)
    if np.any(bad):
        idx = _first_bad(bad)
        raise MDPError(f"array '{name}' index {idx}: state {s[idx]} outside [0, {mdp.n_states})")
    a_out = None
    if actions is not None:
        a = np.asarray(actions).astype(np.int64)
        if a.shape != s.shape:
            raise MDPError(f"array 'actions' must have the shape of '{name}' {s.shape}, got {a.shape}")
        bad = (a < 0) | (a >= mdp.n_actions)
        if np.any(bad):
            idx = _first_bad(bad)
            raise MDPError(f"array 'actions' index {idx}: action {a[idx]} outside [0, {mdp.n_actions})")
        a_out = a
    return s, a_out


def check_features(mdp: TabularMDP, features: np.ndarray, *, name: str = "features") -> np.ndarray:
    """Check a replacement feature matrix has S rows; name the array and sizes otherwise."""
    f = np.asarray(features, dtype=np.float64)
    if f.ndim != 2 or f.shape[0] != mdp.n_states:
        raise MDPError(f"array '{name}' must have shape (S={mdp.n_states}, K), got {f.shape}")
    return f
