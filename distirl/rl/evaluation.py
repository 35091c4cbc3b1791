"""Evaluating a policy: its deterministic actions on a fresh env, the true reward, seeded episodes."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from distirl.envs.make import EnvConfig, as_float32, make_env
from distirl.nets.policy import ActorCritic


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation protocol: a separate env, the deterministic policy, true reward."""

    episodes: int = 10
    """Episodes per evaluation."""
    every_updates: int = 5
    """Evaluate after every this many updates (and at the end)."""
    target_return: float = float("inf")
    """Stop training once an evaluation reaches this mean return."""
    seed_offset: int = 10_000
    """Evaluation env seeds start at run.seed + seed_offset."""
    asynchronous: bool = True
    """With Ray, evaluations during training run on an evaluation actor with the latest weights while the learner
    goes on training (the final one runs on the learner); False evaluates on the learner, which then waits."""

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.every_updates < 1:
            raise ValueError("eval.episodes and eval.every_updates must be >= 1")


def play_episodes(policy: ActorCritic, env: Any, *, episodes: int, first_seed: int,
                  observe: Callable[[np.ndarray, np.ndarray, np.ndarray, bool], None] | None = None
                  ) -> list[tuple[float, int]]:
    """True return and length of ``episodes`` episodes of ``policy``'s deterministic actions on ``env``, episode i
    seeded ``first_seed + i``; ``observe(obs, action, next_obs, terminated)`` sees each step."""
    out = []
    for i in range(episodes):
        obs, _ = env.reset(seed=first_seed + i)
        total, steps, done = 0.0, 0, False
        while not done:
            a = policy.greedy(as_float32(obs)[None])[0]
            if not policy.discrete:
                a = np.clip(a, env.action_space.low, env.action_space.high)
            next_obs, r, term, trunc, _ = env.step(a)
            if observe is not None:
                observe(obs, a, next_obs, bool(term))
            obs = next_obs
            total += float(r)
            steps += 1
            done = term or trunc
        out.append((total, steps))
    return out


def evaluate_policy(policy: ActorCritic, env_config: EnvConfig, *, episodes: int, first_seed: int) -> float:
    """Mean true return of ``policy``'s deterministic actions over ``episodes`` episodes of a fresh env, episode i
    seeded ``first_seed + i`` (the same episodes wherever it runs)."""
    env = make_env(env_config)
    try:
        returns = [r for r, _ in play_episodes(policy, env, episodes=episodes, first_seed=first_seed)]
    finally:
        env.close()
    return float(np.mean(returns))
