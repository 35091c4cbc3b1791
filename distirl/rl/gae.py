"""Generalised advantage estimation (Schulman et al. 2016, "High-dimensional continuous control
using generalized advantage estimation")."""
from __future__ import annotations

import numpy as np
import torch


def gae(
    rewards: np.ndarray,
    values: np.ndarray,
    next_values: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
    gamma: float,
    lam: float,
) -> np.ndarray:
    """GAE(lambda) advantages over time-major (T, M) arrays.

    delta_t = r_t + gamma * (1 - terminated_t) * V(s'_t) - V(s_t), where s'_t is the true next
    state (so a time-limit truncation still bootstraps), and
    A_t = delta_t + gamma * lambda * (1 - done_t) * A_{t+1} with done_t = terminated_t or truncated_t.
    The recursion stops at the end of the fragment (A_T = 0; the bootstrap is in delta).
    """
    r = np.asarray(rewards, np.float64)
    not_term = 1.0 - np.asarray(terminated, np.float64)
    not_done = 1.0 - np.maximum(np.asarray(terminated, np.float64), np.asarray(truncated, np.float64))
    delta = r + gamma * not_term * np.asarray(next_values, np.float64) - np.asarray(values, np.float64)
    adv = np.zeros_like(delta)
    running = np.zeros(delta.shape[1:], np.float64)
    for t in range(delta.shape[0] - 1, -1, -1):
        running = delta[t] + gamma * lam * not_done[t] * running
        adv[t] = running
    return adv.astype(np.float32)


def standardize_advantages(adv: torch.Tensor) -> torch.Tensor:
    """(A - mean A) / (std A + 1e-8); a single advantage is returned as it is."""
    return (adv - adv.mean()) / (adv.std() + 1e-8) if len(adv) > 1 else adv
