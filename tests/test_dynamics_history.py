"""Dynamics models that see past observations and actions (``model.history``)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from distirl.planning.dynamics import DynamicsConfig, DynamicsModel, prediction_errors, shift_history, stack_history
from distirl.planning.loop import Episode, TransitionData, run_episode
from distirl.planning.mpc import MPCController, PlannerConfig, sequence_cost
from distirl.planning.optimizers import OptResult
from distirl.planning.tasks import PlanningTask


def reference_history(obs: np.ndarray, actions: np.ndarray, h: int) -> np.ndarray:
    """Row by row: o_t, o_{t-1} .. o_{t-h} (o_0 before the start), then a_{t-1} .. a_{t-h} (0 before the start)."""
    rows = []
    for t in range(len(obs)):
        row = [obs[max(t - j, 0)] for j in range(h + 1)]
        row += [actions[t - j] if t - j >= 0 else np.zeros(actions.shape[1], np.float32) for j in range(1, h + 1)]
        rows.append(np.concatenate(row))
    return np.stack(rows)


@pytest.mark.parametrize("h", [0, 1, 3])
@pytest.mark.parametrize("extra_action", [False, True])
def test_stack_history_matches_a_plain_loop(h, extra_action):
    rng = np.random.default_rng(h)
    obs = rng.standard_normal((7, 3)).astype(np.float32)
    acts = rng.standard_normal((7 if extra_action else 6, 2)).astype(np.float32)
    z = stack_history(obs, acts, h)
    assert z.shape == (7, 3 * (h + 1) + 2 * h)
    np.testing.assert_array_equal(z, reference_history(obs, acts, h))
    # shifting a model state by the next observation and the action taken gives the next model state
    for t in range(6):
        nxt = shift_history(torch.from_numpy(z[t:t + 1]), torch.from_numpy(obs[t + 1:t + 2]),
                            torch.from_numpy(acts[t:t + 1]), 3, h)
        np.testing.assert_array_equal(nxt.numpy()[0], z[t + 1])
    with pytest.raises(ValueError, match="7 observations need 6 or 7 actions, got 4"):
        stack_history(obs, acts[:4], h)


def second_order_episodes(n: int, t_len: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Only the position of x' = 0.8 x + v, v' = 0.5 v + a is observed: one past step makes it Markov."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x, v = rng.uniform(-1, 1), rng.uniform(-1, 1)
        xs, acts = [x], []
        for _ in range(t_len):
            a = rng.uniform(-1, 1)
            x, v = 0.8 * x + v, 0.5 * v + a
            xs.append(x)
            acts.append(a)
        out.append((np.array(xs, np.float32)[:, None], np.array(acts, np.float32)[:, None]))
    return out


def test_a_history_model_learns_what_a_markov_model_cannot():
    train, test = second_order_episodes(40, 40, 0), second_order_episodes(5, 40, 1)
    errors = {}
    for h in (0, 1):
        data = TransitionData()
        for o, a in train:
            data.add(Episode(obs=o, actions=a, ret=0.0, env_steps=len(a), terminated=False))
        model = DynamicsModel(state_dim=1, action_dim=1, config=DynamicsConfig(hidden=32, epochs=60, history=h), seed=0)
        model.train(*data.arrays(h))
        errors[h] = prediction_errors(model, test, horizon=5)
    # v_t = 0.5 (x_t - 0.8 x_{t-1}) + a_{t-1}: the history model's error is far smaller
    assert errors[1]["one_step_nmse"] < 0.1 * errors[0]["one_step_nmse"]
    assert errors[1]["h5_nmse"] < 0.1 * errors[0]["h5_nmse"]


def test_sequence_cost_rewards_the_observations_of_a_history_rollout():
    rng = np.random.default_rng(0)
    model = DynamicsModel(state_dim=2, action_dim=1, config=DynamicsConfig(hidden=8, epochs=2, history=2), seed=0)
    z = rng.standard_normal((50, model.z_dim)).astype(np.float32)
    model.train(z, rng.standard_normal((50, 1)).astype(np.float32), rng.standard_normal((50, 2)).astype(np.float32))
    task = PlanningTask(env_id="toy", reward=lambda o, a, o2: -(o2 ** 2).sum(axis=1) - 0.1 * (a ** 2).sum(axis=1),
                        done=None)
    z0, acts = z[0], rng.uniform(-1, 1, (6, 4, 1))
    got = sequence_cost(model, task, z0, acts, PlannerConfig(horizon=4, budget=6, population=6))
    states, _ = model.rollout(z0, acts)                        # (P, H + 1, D) observations
    want = [sum((states[p, t + 1] ** 2).sum() + 0.1 * acts[p, t, 0] ** 2 for t in range(4)) for p in range(6)]
    np.testing.assert_allclose(got, want, rtol=1e-5)


class RecordingPlanner:
    """Returns a fixed ramp of actions and remembers the model states it was asked to plan from."""

    def __init__(self) -> None:
        self.seen: list[np.ndarray] = []

    def plan(self, obs, init, rng):
        self.seen.append(obs.copy())
        return OptResult(best=np.full((2, 1), 0.1 * len(self.seen), np.float32), cost=0.0, evaluations=1)


def test_controller_plans_from_the_episode_history():
    import gymnasium as gym

    planner = RecordingPlanner()
    ctl = MPCController(planner=planner, config=PlannerConfig(horizon=2, budget=1, population=1), history=2,
                        action_dim=1)
    env = gym.make("Pendulum-v1", max_episode_steps=6)
    ctl.reset(seed=0)
    ep = run_episode(env, ctl.act, seed=0)
    np.testing.assert_array_equal(np.stack(planner.seen), stack_history(ep.obs, ep.actions, 2)[:-1])
    ctl.reset(seed=1)                                          # a new episode forgets the old one's history
    planner.seen.clear()
    obs = np.ones(3, np.float32)
    ctl.act(obs)
    np.testing.assert_array_equal(planner.seen[0], np.concatenate([obs, obs, obs, np.zeros(2, np.float32)]))
    with pytest.raises(ValueError, match="history 1 needs action_dim >= 1"):
        MPCController(planner=planner, config=PlannerConfig(horizon=2, budget=1, population=1), history=1)


def test_history_model_files_name_the_history(tmp_path):
    cfg = DynamicsConfig(hidden=8, epochs=1, history=1)
    m = DynamicsModel(state_dim=3, action_dim=1, config=cfg, seed=0)
    rng = np.random.default_rng(0)
    z, a = rng.standard_normal((32, m.z_dim)).astype(np.float32), rng.standard_normal((32, 1)).astype(np.float32)
    m.train(z, a, z[:, :3] + 0.1 * a)
    m.save(tmp_path / "m.npz")
    m2 = DynamicsModel(state_dim=3, action_dim=1, config=cfg, seed=1)
    m2.load(tmp_path / "m.npz")
    np.testing.assert_array_equal(m2.predict(z, a), m.predict(z, a))
    with pytest.raises(ValueError, match=r"history 0\) expects \(1, 4, 8\)"):
        DynamicsModel(state_dim=3, action_dim=1, config=DynamicsConfig(hidden=8), seed=0).load(tmp_path / "m.npz")
    with pytest.raises(ValueError, match="states have 3 columns, the model state has 7"):
        m.train(z[:, :3], a, z[:, :3])
    with pytest.raises(ValueError, match="model.history must be >= 0"):
        DynamicsConfig(history=-1)
