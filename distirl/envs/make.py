"""Environment construction from config, with env ids checked before any actor starts."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import distirl.envs  # noqa: F401  (registers the distirl/ ids)
from distirl.config import ConfigError
from distirl.envs.vector import VectorEnv


@dataclass(frozen=True)
class EnvConfig:
    """Which environment, and how many copies each rollout worker steps."""

    id: str = "InvertedPendulum-v5"
    """A gymnasium id (``distirl/...`` ids are this project's)."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments for ``gymnasium.make``."""
    num_envs: int = 8
    """Copies per rollout worker (a synchronous vector env)."""
    max_episode_steps: int = 0
    """Override of the id's time limit (>= 1); 0 keeps the registered one."""

    def __post_init__(self) -> None:
        check_env_id(self.id)
        if self.num_envs < 1:
            raise ValueError(f"env.num_envs must be >= 1, got {self.num_envs}")
        if self.max_episode_steps < 0:
            raise ConfigError(f"env.max_episode_steps must be >= 1 when set (0 keeps the registered time limit of "
                              f"{self.id}), got {self.max_episode_steps}")
        if self.kwargs:
            check_env_kwargs(self)


_CHECKED_KWARGS: set[tuple[str, str]] = set()
"""(id, repr of kwargs) already constructed once in this process by :func:`check_env_kwargs`."""


def check_env_kwargs(config: EnvConfig) -> None:
    """Construct one env of ``config`` (once per id and kwargs in a process) and turn the constructor's complaint
    about ``env.kwargs`` into a ConfigError naming the key, so a bad keyword fails at config time, before any run
    folder exists. Configs without kwargs construct nothing here."""
    key = (config.id, repr(sorted(config.kwargs.items(), key=lambda kv: str(kv[0]))))
    if key in _CHECKED_KWARGS:
        return
    try:
        env = gym.make(config.id, **config.kwargs)
    except (TypeError, ValueError, AssertionError, gym.error.Error) as exc:
        raise ConfigError(f"env.kwargs {config.kwargs!r} do not construct {config.id}: "
                          f"{type(exc).__name__}: {exc}") from None
    env.close()
    _CHECKED_KWARGS.add(key)


def check_env_id(env_id: str) -> None:
    """Raise a ValueError naming ``env_id`` and close matches when gymnasium does not know it."""
    if env_id in gym.registry:
        return
    import difflib

    close = difflib.get_close_matches(env_id, list(gym.registry), n=5, cutoff=0.5)
    raise ValueError(f"unknown env id {env_id!r} (key 'env.id'); close matches: {close or 'none'}")


def make_env(config: EnvConfig, **extra: Any) -> gym.Env:
    """One environment instance of ``config``."""
    kwargs = dict(config.kwargs, **extra)
    if config.max_episode_steps:
        kwargs["max_episode_steps"] = config.max_episode_steps
    return gym.make(config.id, **kwargs)


def make_vector_env(config: EnvConfig) -> VectorEnv:
    """``config.num_envs`` copies stepped in this process, each reset in the step it ends."""
    return VectorEnv(lambda: make_env(config), config.num_envs)


def spaces_of(config: EnvConfig) -> tuple[gym.Space, gym.Space]:
    """Observation and action space of one copy (builds and closes an instance)."""
    env = make_env(config)
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def as_float32(x: Any) -> np.ndarray:
    """Observations as float32 (MuJoCo returns float64)."""
    return np.asarray(x, dtype=np.float32)
