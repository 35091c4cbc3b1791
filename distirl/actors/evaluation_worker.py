"""Evaluation off the learner: a Ray actor that plays evaluation episodes with published weights while the
learner goes on training."""
from __future__ import annotations

from typing import Any

import numpy as np
import ray

from distirl.envs.make import EnvConfig, spaces_of
from distirl.nets.policy import PolicyConfig
from distirl.nets.squashed import PolicyKind, make_policy
from distirl.rl.evaluation import EvalConfig, evaluate_policy


@ray.remote
class EvaluationWorker:
    """A policy copy and the evaluation protocol of :class:`~distirl.rl.learner.Learner` (same episodes, same
    seeds), for ``(version, weights)`` payloads from the object store."""

    def __init__(self, *, env: EnvConfig, policy: PolicyConfig, evaluation: EvalConfig, seed: int,
                 kind: PolicyKind = "gaussian") -> None:
        self.env, self.evaluation, self.seed = env, evaluation, seed
        self.policy = make_policy(*spaces_of(env), policy, kind)

    def evaluate(self, payload: tuple[int, dict[str, np.ndarray]], episodes: int | None = None) -> tuple[int, float]:
        """``(version, mean return)`` of the weights in ``payload``."""
        version, weights = payload
        self.policy.set_weights(weights)
        return version, evaluate_policy(self.policy, self.env, episodes=episodes or self.evaluation.episodes,
                                        first_seed=self.seed + self.evaluation.seed_offset)

    def ping(self) -> Any:
        """Liveness check."""
        return True
