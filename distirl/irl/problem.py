"""One inverse RL problem on a known tabular MDP: the model, and what the learner is told about the expert."""
from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from distirl.envs.tabular_mdp import ROW_TOL, MDPError, TabularMDP, validate_trajectories
from distirl.types import TabularDemonstrations

#: a policy's feature expectations: pi (S, A) -> mu(pi) (K,)
FeatureExpectations = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True, kw_only=True)
class IRLProblem:
    """Model and expert information; each algorithm uses the fields it names in its ``requires``."""

    mdp: TabularMDP
    """Dynamics P (S, A, S), state features phi (S, K), discount gamma, horizon and p0."""
    demos: TabularDemonstrations | None = None
    """(M, T) expert trajectories, checked against ``mdp``; their length T is the horizon of
    finite-horizon statistics (MaxEnt's backward pass, MMP's and APP's visitation counts)."""
    expert_policy: np.ndarray | None = None
    """(S, A) the expert's policy where it is known (tabular worlds), else None."""
    feature_expectations: FeatureExpectations | None = None
    """Estimator of a learner policy's discounted feature expectations over the demonstrations' length
    (e.g. Monte Carlo on the real environment); None: exact on ``mdp``."""

    def __post_init__(self) -> None:
        if not isinstance(self.mdp, TabularMDP):
            raise TypeError(f"field 'mdp' must be a TabularMDP, got {type(self.mdp).__name__}")
        if self.demos is not None:
            states, actions = validate_trajectories(self.mdp, self.demos.states, self.demos.actions)
            object.__setattr__(self, "demos", TabularDemonstrations(states=states, actions=actions))
        if self.expert_policy is not None:
            object.__setattr__(self, "expert_policy", check_policy(self.mdp, self.expert_policy, name="expert_policy"))

    def require(self, fields: Iterable[str], who: str) -> None:
        """Raise an MDPError naming ``who`` and every field of ``fields`` that this problem lacks."""
        missing = [f for f in fields if getattr(self, f) is None]
        if missing:
            raise MDPError(f"{who} needs the problem field(s) {missing}, which this problem does not have")


def check_policy(mdp: TabularMDP, pi: Any, *, name: str = "policy") -> np.ndarray:
    """A stochastic policy (S, A) of ``mdp`` as float64: non-negative, finite rows summing to 1."""
    pi = np.asarray(pi, dtype=np.float64)
    if pi.shape != (mdp.n_states, mdp.n_actions):
        raise MDPError(f"array '{name}' must have shape (S, A) = ({mdp.n_states}, {mdp.n_actions}), got {pi.shape}")
    if not np.all(np.isfinite(pi)) or np.any(pi < 0):
        s = int(np.argwhere(~np.isfinite(pi) | (pi < 0))[0, 0])
        raise MDPError(f"array '{name}' row {s} has a negative or non-finite probability")
    rows = pi.sum(axis=1)
    if np.any(np.abs(rows - 1.0) > ROW_TOL):
        s = int(np.argmax(np.abs(rows - 1.0) > ROW_TOL))
        raise MDPError(f"array '{name}': row {s} sums to {rows[s]:.9g}, not 1")
    return pi
