"""The inverse RL algorithms on tabular problems, by name: each is built from its own config dataclass and
exposes ``fit(problem) -> IRLResult``."""
from __future__ import annotations

from typing import Any, ClassVar, Protocol

from distirl.config import ConfigError
from distirl.irl.app import ApprenticeshipLearning
from distirl.irl.deep_maxent import DeepMaxEntIRL
from distirl.irl.gcl import GuidedCostLearning
from distirl.irl.linear import LinearIRL
from distirl.irl.maxent import MaxEntIRL
from distirl.irl.mmp import MaximumMarginPlanning
from distirl.irl.problem import IRLProblem
from distirl.irl.result import IRLResult


class IRLAlgorithm(Protocol):
    """An inverse RL algorithm: ``cls(cfg)`` with ``cfg`` a ``cls.config_cls``, then ``fit(problem)``."""

    config_cls: ClassVar[type]
    """The config dataclass its constructor takes."""
    requires: ClassVar[frozenset[str]]
    """The :class:`IRLProblem` fields ``fit`` needs (e.g. ``demos``, ``expert_policy``)."""

    def fit(self, problem: IRLProblem) -> IRLResult:
        """Learn a reward for ``problem``."""
        ...


#: registry name -> algorithm class
IRL_ALGORITHMS: dict[str, type] = {
    "linear": LinearIRL,
    "app": ApprenticeshipLearning,
    "mmp": MaximumMarginPlanning,
    "maxent": MaxEntIRL,
    "deep_maxent": DeepMaxEntIRL,
    "gcl": GuidedCostLearning,
}


def make_irl(name: str, cfg: Any) -> IRLAlgorithm:
    """The algorithm called ``name``, built from ``cfg`` (an instance of its ``config_cls``)."""
    if name not in IRL_ALGORITHMS:
        raise ConfigError(f"unknown IRL algorithm {name!r}; known: {sorted(IRL_ALGORITHMS)}")
    cls = IRL_ALGORITHMS[name]
    if not isinstance(cfg, cls.config_cls):
        raise TypeError(f"IRL algorithm {name!r} takes a {cls.config_cls.__name__}, got {type(cfg).__name__}")
    return cls(cfg)
