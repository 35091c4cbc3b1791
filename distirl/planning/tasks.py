"""What a planner optimises on each environment: a batched reward of ``(obs, action, next_obs)`` and a
batched termination test of observations.

The Quanser environments supply ``reward_batch`` themselves; their termination boxes are restated here on
observations (the exact states are not observed). Pendulum-v1 gets its reward written out from gymnasium's
definition, ``-(angle_normalize(th)^2 + 0.1 th_dot^2 + 0.001 u^2)`` with ``u`` clipped to +-2.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

RewardFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
DoneFn = Callable[..., np.ndarray]


@dataclass(frozen=True)
class PlanningTask:
    """Reward and termination of one environment, on observation batches."""

    env_id: str
    """Gymnasium id this task describes."""
    reward: RewardFn
    """``(obs (B, D), action (B, A), next_obs (B, D)) -> (B,)`` step reward."""
    done: DoneFn | None
    """``(obs (B, D), scale=1.0) -> (B,)`` bool: the episode would end at this observation, with the
    termination box shrunk by ``scale`` (< 1: a safety margin for planning); None: never."""


def pendulum_reward(obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> np.ndarray:
    """Pendulum-v1's reward from the pre-step observation ``(cos th, sin th, th_dot)`` and the torque."""
    th = np.arctan2(obs[:, 1], obs[:, 0])
    u = np.clip(action[:, 0], -2.0, 2.0)
    return -(th ** 2 + 0.1 * obs[:, 2] ** 2 + 0.001 * u ** 2)


def qube_done(obs: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Qube leaves its state box: ``|th| > 2`` or a rate beyond (30, 40) rad/s (angles from cos and sin)."""
    from distirl.envs.quanser.qube import STATE_MAX

    lim = scale * STATE_MAX
    th = np.arctan2(obs[:, 1], obs[:, 0])
    return (np.abs(th) > lim[0]) | (np.abs(obs[:, 4]) > lim[2]) | (np.abs(obs[:, 5]) > lim[3])


def ball_balancer_done(obs: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Ball balancer leaves its box: the positions (and filtered rates, a proxy of the true ones)."""
    from distirl.envs.quanser.ball_balancer import STATE_MAX

    return np.any(np.abs(obs) > scale * STATE_MAX, axis=1)


def cartpole_done(obs: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Cart-pole reaches the end of its safe range, ``|x| > 0.407 - 0.1``."""
    from distirl.envs.quanser.cartpole import SAFE_RANGE, X_LIM

    return np.abs(obs[:, 0]) > scale * (X_LIM - SAFE_RANGE)


_DONE: dict[str, DoneFn] = {
    "distirl.envs.quanser.qube:QubeEnv": qube_done,
    "distirl.envs.quanser.ball_balancer:BallBalancerEnv": ball_balancer_done,
    "distirl.envs.quanser.cartpole:CartpoleSwingEnv": cartpole_done,
}


def make_task(env: gym.Env) -> PlanningTask:
    """The planning task of a built environment (its spec names the id); a ValueError for unknown ones."""
    env_id = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
    base = env.unwrapped
    if hasattr(base, "reward_batch"):
        entry = env.spec.entry_point if env.spec is not None else ""
        return PlanningTask(env_id=env_id, reward=base.reward_batch, done=_DONE.get(str(entry)))
    if env_id.startswith("Pendulum"):
        return PlanningTask(env_id=env_id, reward=pendulum_reward, done=None)
    raise ValueError(f"env.id: no planning reward for {env_id!r}; planning supports Pendulum-v1 and the "
                     "distirl/ Quanser ids (environments with a reward_batch method)")
