"""A lean synchronous vector env: M copies stepped in a loop, reset in the same step they end.

Lighter than ``gymnasium.vector.SyncVectorEnv`` (no per-step info merging), and it hands back the
true final observation of each finished episode directly.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from distirl.envs.snapshot import env_state, set_env_state


class VectorEnv:
    """``M`` environments from ``make``; observations are float32 arrays of shape (M, obs_dim)."""

    def __init__(self, make: Callable[[], gym.Env], num_envs: int) -> None:
        self.envs = [make() for _ in range(num_envs)]
        self.num_envs = num_envs
        self.observation_space = self.envs[0].observation_space
        self.action_space = self.envs[0].action_space
        dim = int(np.prod(self.observation_space.shape))
        self._obs = np.zeros((num_envs, dim), np.float32)

    def reset(self, seed: int) -> np.ndarray:
        """Reset copy i with seed ``seed + i``; returns the first observations."""
        for i, env in enumerate(self.envs):
            obs, _ = env.reset(seed=seed + i)
            self._obs[i] = obs
        return self._obs.copy()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step every copy; returns (obs after auto-reset, rewards, terminated, truncated, true next obs)."""
        m = self.num_envs
        final = np.empty_like(self._obs)
        rewards = np.empty(m, np.float32)
        terminated, truncated = np.zeros(m, bool), np.zeros(m, bool)
        for i, env in enumerate(self.envs):
            obs, r, te, tr, _ = env.step(actions[i])
            final[i] = obs
            rewards[i], terminated[i], truncated[i] = r, te, tr
            if te or tr:
                obs, _ = env.reset()
            self._obs[i] = obs
        return self._obs.copy(), rewards, terminated, truncated, final

    def state(self) -> list[dict[str, Any]]:
        """Every copy's :func:`~distirl.envs.snapshot.env_state` (a SnapshotError for an unsupported env)."""
        return [env_state(env) for env in self.envs]

    def load_state(self, states: list[dict[str, Any]], obs: np.ndarray) -> None:
        """Restore :meth:`state` output and the current observations ``obs`` (M, obs_dim)."""
        if len(states) != self.num_envs or np.shape(obs) != self._obs.shape:
            raise ValueError(f"vector env state of {len(states)} copies, observations {np.shape(obs)}; this one has "
                             f"{self.num_envs} copies, observations {self._obs.shape}")
        for env, s in zip(self.envs, states):
            set_env_state(env, s)
        self._obs[...] = obs

    def close(self) -> None:
        """Close every copy."""
        for env in self.envs:
            env.close()
