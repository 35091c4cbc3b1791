"""bench.gait: the forward-velocity column, per-episode rows against a plain loop over the simulator's state, and the
learned reward with the velocity shifted."""
from __future__ import annotations

import numpy as np
import pytest

from bench.gait import episode_rows, forward_velocity_column, reward_by_velocity_shift
from distirl.config import ConfigError
from distirl.data.demos import Transitions
from distirl.envs.make import EnvConfig, make_env


class ConstantPolicy:
    """Always the same action (the interface bench.gait drives)."""

    discrete = False

    def __init__(self, action: np.ndarray) -> None:
        self.action = action

    def greedy(self, obs: np.ndarray) -> np.ndarray:
        return self.action[None]


@pytest.mark.parametrize("env_id", ["Hopper-v5", "HalfCheetah-v5"])
def test_the_column_is_the_torso_x_velocity(env_id):
    env = make_env(EnvConfig(id=env_id))
    column = forward_velocity_column(env, env_id)
    env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
        assert obs[column] == pytest.approx(float(env.unwrapped.data.qvel[0]), rel=1e-6, abs=1e-9)
    env.close()


def test_episode_rows_match_a_plain_loop():
    env = make_env(EnvConfig(id="Hopper-v5"))
    policy = ConstantPolicy(np.array([0.3, -0.2, 0.5], np.float32))
    rows = episode_rows(policy, env, forward_velocity_column(env, "Hopper-v5"), episodes=2, first_seed=7)
    for i, row in enumerate(rows):
        env.reset(seed=7 + i)
        speeds, total, done = [float(env.unwrapped.data.qvel[0])], 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(policy.action)
            total += float(r)
            done = term or trunc
            if not done:
                speeds.append(float(env.unwrapped.data.qvel[0]))
        assert row["length"] == len(speeds) and row["return"] == pytest.approx(total)
        assert row["forward_velocity"] == pytest.approx(np.mean(speeds), rel=1e-5)
    env.close()


def test_an_env_without_a_forward_velocity_column_is_named():
    env = make_env(EnvConfig(id="Pendulum-v1"))
    with pytest.raises(ConfigError, match="Pendulum-v1"):
        forward_velocity_column(env, "Pendulum-v1")
    env.close()


class VelocityReward:
    """A reward of 2 x the velocity before the step plus the velocity after it, 0 where the step terminated."""

    def __init__(self, column: int) -> None:
        self.column = column

    def reward(self, obs, act, next_obs, done):
        return (2.0 * obs[:, self.column] + next_obs[:, self.column]) * (1.0 - done)


def test_shifting_the_velocity_moves_a_known_reward_by_its_slope():
    env = make_env(EnvConfig(id="Hopper-v5"))
    column = forward_velocity_column(env, "Hopper-v5")
    steps = []
    episode_rows(ConstantPolicy(np.array([0.3, -0.2, 0.5], np.float32)), env, column, episodes=2, first_seed=3,
                 steps=steps)
    env.close()
    obs, actions, next_obs, done = (np.asarray(x) for x in zip(*steps))
    assert done.sum() == 2 and all(done[i] or np.array_equal(next_obs[i], obs[i + 1]) for i in range(len(obs) - 1))
    batch = Transitions(obs=obs.astype(np.float32), actions=actions.astype(np.float32),
                        next_obs=next_obs.astype(np.float32), done=done.astype(bool))
    got = reward_by_velocity_shift(VelocityReward(column), batch, column, [0.0, 0.5])
    live = 1.0 - done
    base = float(np.mean((2.0 * obs[:, column] + next_obs[:, column]) * live))
    assert got["+0"] == pytest.approx(base, rel=1e-5)
    assert got["+0.5"] == pytest.approx(base + 1.5 * live.mean(), rel=1e-5)   # slope 3 on the live steps
