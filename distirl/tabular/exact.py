"""Exact policy evaluation on a tabular model (no sampling noise).

A model has ``P`` ``(S, A, S)`` (mass missing from a row ends the episode), ``R`` ``(S, A)``
expected reward, ``W`` ``(S, A)`` probability of ending the episode with a win, and ``start``
``(S,)``. Reference: Sutton & Barto (2018), eq. 4.4 solved as a linear system.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


def as_policy_matrix(policy: np.ndarray, n_actions: int) -> np.ndarray:
    """``(S, A)`` action probabilities from a deterministic ``(S,)`` policy or a ``(S, A)`` one."""
    policy = np.asarray(policy)
    if policy.ndim == 1:
        if policy.min() < 0 or policy.max() >= n_actions:
            bad = int(np.argmax((policy < 0) | (policy >= n_actions)))
            raise ValueError(f"policy[{bad}] = {policy[bad]} is not an action in 0..{n_actions - 1}")
        pi = np.zeros((policy.size, n_actions))
        pi[np.arange(policy.size), policy.astype(int)] = 1.0
        return pi
    if policy.ndim == 2 and policy.shape[1] == n_actions:
        return policy.astype(float)
    raise ValueError(f"policy: expected shape (S,) or (S, {n_actions}), got {policy.shape}")


def policy_evaluation(
    P: np.ndarray, R: np.ndarray, pi: np.ndarray, gamma: float = 1.0, block_size: int | None = None
) -> np.ndarray:
    """``v_pi = (I - gamma P_pi)^-1 r_pi`` for an ``(S, A)`` policy ``pi`` (S&B eq. 4.4, exactly).

    With ``block_size`` b, ``P`` must be block-diagonal in blocks of b states (no mass leaves a
    block) and the system is solved block by block, in one batched call.
    """
    r_pi = np.einsum("sa,sa->s", pi, R)
    S = P.shape[0]
    if block_size is None:
        P_pi = np.einsum("sa,sat->st", pi, P)
        return np.linalg.solve(np.eye(S) - gamma * P_pi, r_pi)
    if S % block_size:
        raise ValueError(f"block_size {block_size} does not divide the {S} states")
    k, b = S // block_size, block_size
    rows = np.arange(S).reshape(k, b)
    Pb = P.reshape(k, b, P.shape[1], k, b)[np.arange(k), :, :, np.arange(k), :]  # (k, b, A, b)
    P_pi = np.einsum("kia,kiaj->kij", pi[rows], Pb)
    v = np.linalg.solve(np.eye(b) - gamma * P_pi, r_pi[rows][..., None])[..., 0]
    return v.reshape(S)


def q_from_v(P: np.ndarray, R: np.ndarray, v: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """``q(s, a) = R(s, a) + gamma sum_s' P(s' | s, a) v(s')``."""
    return R + gamma * np.einsum("sat,t->sa", P, v)


def greedy(q: np.ndarray) -> np.ndarray:
    """Greedy deterministic policy ``(S,)``; ties go to the lowest action index (as ``np.argmax``)."""
    return np.argmax(q, axis=1)


@dataclass(frozen=True)
class PolicyScore:
    """Exact, undiscounted scores of a policy from the model's start distribution."""

    expected_return: float
    """``sum_s start(s) v_pi(s)`` with gamma = 1."""
    win_rate: float
    """Probability the episode ends with a win."""
    values: np.ndarray
    """``(S,)`` undiscounted state values v_pi."""

    def as_dict(self) -> dict[str, float]:
        """The scalar scores."""
        return {"expected_return": self.expected_return, "win_rate": self.win_rate}


def score_policy(model: Any, policy: np.ndarray) -> PolicyScore:
    """Expected return and win rate of ``policy`` on ``model``, both exact (gamma = 1)."""
    pi = as_policy_matrix(policy, model.R.shape[1])
    block = getattr(model, "block_size", None)
    v = policy_evaluation(model.P, model.R, pi, 1.0, block)
    wins = policy_evaluation(model.P, model.W, pi, 1.0, block)
    return PolicyScore(expected_return=float(model.start @ v), win_rate=float(model.start @ wins), values=v)
