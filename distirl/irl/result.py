"""What an inverse RL algorithm returns: the learned reward, its trace and the algorithm's own figures."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True, kw_only=True)
class IRLResult:
    """The outcome of ``fit(problem)``; the reward is over the problem's states."""

    reward: np.ndarray
    """(S,) float64: learned reward, received in each state."""
    weights: np.ndarray | None = None
    """(K,) float64: weights of ``reward = features @ weights`` where the reward is linear in the features, else
    None."""
    history: tuple[dict, ...] = ()
    """Per logged iteration, the algorithm's metrics (``iteration`` plus scalars such as ``objective``)."""
    status: str = "ok"
    """'ok', or why the algorithm stopped (a solver status, 'converged', 'stalled', 'max_iterations')."""
    policy: np.ndarray | None = None
    """(S, A): a policy the algorithm itself selects (APP: the learner closest to the expert), else None."""
    summary: Mapping[str, Any] = field(default_factory=dict)
    """Plain scalars for a run's summary (e.g. APP's iterations and feature-match error)."""
    info: Mapping[str, Any] = field(default_factory=dict)
    """Algorithm-specific extras that are not plain scalars (e.g. APP's policies and their feature expectations)."""

    def __post_init__(self) -> None:
        reward = np.asarray(self.reward)
        if reward.ndim != 1:
            raise ValueError(f"field 'reward' must have shape (S,), got {reward.shape}")
        if self.weights is not None and np.ndim(self.weights) != 1:
            raise ValueError(f"field 'weights' must have shape (K,), got {np.shape(self.weights)}")
        if self.policy is not None and (np.ndim(self.policy) != 2 or np.shape(self.policy)[0] != reward.shape[0]):
            raise ValueError(f"field 'policy' must have shape (S={reward.shape[0]}, A), got {np.shape(self.policy)}")
