"""Shared pieces of the sampled Easy21 control learners: tables, counts, schedules, greedy policy.

Tables are flat Python lists over the 210 live states (index ``(dealer - 1) * 21 + player - 1``),
one list per action, because scalar list indexing is the fastest thing a Python loop can do.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from distirl.config import ConfigError
from distirl.envs.easy21 import N_STATES
from distirl.tabular.exact import greedy
from distirl.tabular.sampling import Easy21Deals

EPSILON_SCHEDULES = ("constant", "visits")
ALPHA_SCHEDULES = ("constant", "visits")


def check_exploration(cfg: Any) -> None:
    """Validate ``gamma``, ``epsilon`` and ``epsilon_n0`` fields shared by the learner configs."""
    if not 0.0 < cfg.gamma <= 1.0:
        raise ConfigError(f"gamma must be in (0, 1], got {cfg.gamma}")
    if not 0.0 <= cfg.epsilon <= 1.0:
        raise ConfigError(f"epsilon must be in [0, 1], got {cfg.epsilon}")
    if cfg.epsilon_n0 <= 0:
        raise ConfigError(f"epsilon_n0 must be > 0, got {cfg.epsilon_n0}")


def check_step_size(cfg: Any) -> None:
    """Validate ``alpha`` and ``alpha_power`` of a learner config."""
    if not 0.0 < cfg.alpha <= 1.0:
        raise ConfigError(f"alpha must be in (0, 1], got {cfg.alpha}")
    if not 0.5 < cfg.alpha_power <= 1.0:
        raise ConfigError(f"alpha_power must be in (0.5, 1], got {cfg.alpha_power}")


def visit_epsilon(n0: float, n_s: int) -> float:
    """GLIE exploration ``epsilon_t = N0 / (N0 + N(s_t))`` (Silver's Easy21 assignment)."""
    return n0 / (n0 + n_s)


class TabularLearner:
    """Base of the sampled learners: action-value lists, visit counts, the deal source."""

    def __init__(self, *, dealer_stick: int, seed: int, chunk: int = 65_536, init_q: float = 0.0) -> None:
        self.deals = Easy21Deals(dealer_stick=dealer_stick, seed=seed, chunk=chunk)
        self.q_hit = [float(init_q)] * N_STATES
        self.q_stick = [float(init_q)] * N_STATES
        self.n_hit = [0] * N_STATES
        self.n_stick = [0] * N_STATES
        self.episodes = 0
        self.steps = 0
        self._pool = self.deals.steps()
        self._j = 0

    def q_table(self) -> np.ndarray:
        """``(210, 2)`` action values (columns: hit, stick)."""
        return np.stack([np.array(self.q_hit), np.array(self.q_stick)], axis=1)

    def counts(self) -> np.ndarray:
        """``(210, 2)`` visit counts N(s, a)."""
        return np.stack([np.array(self.n_hit), np.array(self.n_stick)], axis=1)

    def greedy_policy(self) -> np.ndarray:
        """``(210,)`` greedy actions (ties to hit, as the loops choose)."""
        return greedy(self.q_table())

    def train(self, episodes: int) -> dict[str, float]:
        """Run ``episodes`` more episodes; return the block's mean return and steps."""
        if episodes < 0:
            raise ValueError(f"episodes must be >= 0, got {episodes}")
        total_r = 0
        steps0 = self.steps
        done = 0
        while done < episodes:
            n = min(self.deals.chunk, episodes - done)
            total_r += self._run(*self.deals.starts(n))
            done += n
        self.episodes += episodes
        return {"train_return": total_r / max(episodes, 1),
                "steps_per_episode": (self.steps - steps0) / max(episodes, 1)}

    def _run(self, dealer: list[int], player: list[int], final: list[int]) -> int:
        raise NotImplementedError
