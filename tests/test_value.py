"""The MPC terminal value against closed forms: discounted returns, a fit on a chain whose value is known, the
planner cost with ``- gamma^H V(s_H)`` against a one-candidate loop, weights and files, and the config rule."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from distirl.cli import resolve_config
from distirl.config import ConfigError
from distirl.planning.dynamics import DynamicsConfig, DynamicsModel
from distirl.planning.loop import Episode, MBRLConfig, ModelBasedRL
from distirl.planning.mpc import PlannerConfig, sequence_cost
from distirl.planning.tasks import PlanningTask
from distirl.planning.value import TerminalValue, ValueConfig, discounted_returns


@pytest.fixture(autouse=True)
def one_torch_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def test_discounted_returns_closed_form():
    g, t_len, b = 0.9, 7, 2.5
    got = discounted_returns(np.full(t_len, 1.5), g, bootstrap=b)
    k = t_len - np.arange(t_len)                       # steps left
    np.testing.assert_allclose(got, 1.5 * (1 - g ** k) / (1 - g) + g ** k * b, rtol=1e-12)
    assert discounted_returns(np.zeros(0), g).shape == (0,)


def _chain(t_len: int, terminated: bool) -> tuple[np.ndarray, np.ndarray, bool]:
    """Observation = fraction of the episode left; reward 1 per step."""
    obs = (1.0 - np.arange(t_len + 1) / t_len).astype(np.float32)[:, None]
    return obs, np.ones(t_len), terminated


def test_value_fit_recovers_the_chain_value():
    """Reward 1 until termination at T: V(s_t) = (1 - g^(T - t)) / (1 - g)."""
    g, t_len = 0.9, 40
    v = TerminalValue(state_dim=1, config=ValueConfig(hidden=64, epochs=400, rounds=1, batch_size=40), seed=0)
    v.fit([_chain(t_len, True)] * 3, g)
    obs = _chain(t_len, True)[0][:-1]
    truth = (1 - g ** (t_len - np.arange(t_len))) / (1 - g)
    err = np.abs(v(obs) - truth)
    assert err.max() < 0.05 * truth.max() and err.mean() < 0.01 * truth.max()


def test_truncated_episodes_are_bootstrapped():
    """Cut by a time limit, the same chain continues: refits pull the last states' values towards 1 / (1 - g)
    rather than the zero tail of a plain Monte-Carlo return."""
    g, t_len = 0.8, 20
    obs = np.zeros((t_len + 1, 1), np.float32)        # one state: V = 1 / (1 - g) = 5 when never terminated
    cfg = ValueConfig(hidden=8, epochs=100, batch_size=20)
    plain = TerminalValue(state_dim=1, config=ValueConfig(hidden=8, epochs=100, batch_size=20, rounds=1), seed=0)
    boot = TerminalValue(state_dim=1, config=cfg, seed=0)
    plain.fit([(obs, np.ones(t_len), False)], g)
    boot.fit([(obs, np.ones(t_len), False)], g)
    mc_mean = np.mean(discounted_returns(np.ones(t_len), g))
    assert plain(obs[:1])[0] == pytest.approx(mc_mean, rel=0.02)
    assert boot(obs[:1])[0] > plain(obs[:1])[0] + 0.2 * (5.0 - mc_mean)


def _model_with_value(seed: int = 0, hidden_value: int = 8) -> DynamicsModel:
    rng = np.random.default_rng(seed)
    s = rng.uniform(-1, 1, (200, 3)).astype(np.float32)
    a = rng.uniform(-1, 1, (200, 2)).astype(np.float32)
    cfg = DynamicsConfig(hidden=16, epochs=2, value=ValueConfig(hidden=hidden_value, epochs=2, rounds=1))
    m = DynamicsModel(state_dim=3, action_dim=2, config=cfg, seed=seed)
    m.train(s, a, 0.9 * s + 0.1 * np.pad(a, ((0, 0), (0, 1))))
    m.value.fit([(s[:41], rng.normal(size=40), False)], 0.9)
    return m


def test_sequence_cost_adds_discounted_terminal_value_of_survivors():
    m = _model_with_value(1)
    rng = np.random.default_rng(2)
    obs0 = np.array([0.3, -0.2, 0.1], np.float32)
    acts = rng.uniform(-1, 1, (12, 4, 2))
    lim = float(np.median(np.abs(m.rollout(obs0, acts)[0][:, 1:, 0]).max(axis=1)))
    task = PlanningTask(env_id="toy", reward=lambda o, a, o2: -(o2 ** 2).sum(axis=1),
                        done=lambda o, scale=1.0: np.abs(o[:, 0]) > lim * scale)
    cfg = PlannerConfig(horizon=4, budget=12, population=12, gamma=0.9, terminal_penalty=2.0)
    got = sequence_cost(m, task, obs0, acts, cfg)
    survivors = 0
    for p in range(12):
        s, total, alive = obs0[None].astype(np.float64), 0.0, True
        for t in range(4):
            s2 = m.predict(s, acts[p, t:t + 1]).astype(np.float64)
            if alive:
                total -= 0.9 ** t * task.reward(s, acts[p, t:t + 1], s2)[0]
                if abs(s2[0, 0]) > lim:
                    total, alive = total + 2.0, False
            s = s2
        if alive:
            survivors += 1
            total -= 0.9 ** 4 * float(m.value(s)[0])
        assert got[p] == pytest.approx(total, rel=1e-5, abs=1e-6)
    assert 0 < survivors < 12


def test_value_travels_with_the_model_weights_and_files(tmp_path):
    m = _model_with_value(3)
    x = np.random.default_rng(4).normal(size=(5, 3)).astype(np.float32)
    other = DynamicsModel(state_dim=3, action_dim=2, config=m.config, seed=9)
    other.set_weights(m.get_weights(), version=m.version)
    np.testing.assert_array_equal(other.value(x), m.value(x))
    m.save(tmp_path / "m.npz")
    loaded = DynamicsModel(state_dim=3, action_dim=2, config=m.config, seed=5)
    loaded.load(tmp_path / "m.npz")
    assert loaded.value.trained
    np.testing.assert_array_equal(loaded.value(x), m.value(x))
    with pytest.raises(ValueError, match=r"'value.net.0.weight' has shape \(8, 3\).*expects \(4, 3\)"):
        DynamicsModel(state_dim=3, action_dim=2, seed=0,
                      config=DynamicsConfig(hidden=16, value=ValueConfig(hidden=4))).load(tmp_path / "m.npz")
    with pytest.raises(ValueError, match="terminal value .* model.value.hidden is 0"):
        DynamicsModel(state_dim=3, action_dim=2, config=DynamicsConfig(hidden=16), seed=0).load(tmp_path / "m.npz")


class _Scripted:
    """Collector returning fixed episodes: a terminated chain for ``mpc``, for the value-fit wiring."""

    def __init__(self) -> None:
        self.models = 0

    def set_model(self, model) -> None:
        self.models += 1

    def collect(self, policy, seeds):
        rng = np.random.default_rng(seeds[0])
        obs = rng.normal(size=(6, 3)).astype(np.float32)
        return [Episode(obs=obs, actions=rng.normal(size=(5, 2)).astype(np.float32), ret=0.0, env_steps=5,
                        terminated=policy == "mpc", seed=s) for s in seeds]


def test_model_based_rl_fits_the_value_on_controller_episodes_only():
    m = _model_with_value(5)
    m.value.trained = False
    mbrl = ModelBasedRL(collector=_Scripted(), model=m, seed=0, gamma=0.5,
                        config=MBRLConfig(random_episodes=2, iterations=2, heldout_episodes=0),
                        reward_fn=lambda o, a, o2: np.ones(len(o)))
    mbrl.collect_random()
    mbrl.iteration()
    assert not m.value.trained                  # no controller episode yet: nothing to fit on
    mbrl.iteration()
    assert m.value.trained and len(mbrl.controller_episodes) == 2
    assert float(m.value.stats["v_mean"][0]) == pytest.approx(np.mean(discounted_returns(np.ones(5), 0.5)), rel=1e-6)
    with pytest.raises(ValueError, match="discount gamma in"):
        ModelBasedRL(collector=_Scripted(), model=m, config=MBRLConfig(), seed=0, reward_fn=lambda o, a, o2: o)


def test_terminal_value_needs_a_discount():
    with pytest.raises(ConfigError, match=r"planner.gamma must be < 1 with a terminal value"):
        resolve_config("configs/mpc_pendulum.yaml", ["model.value.hidden=16"])
    _, cfg = resolve_config("configs/mpc_pendulum.yaml", ["model.value.hidden=16", "planner.gamma=0.95"])
    assert cfg.model.value.hidden == 16
    with pytest.raises(ConfigError, match=r"model.value.rounds must be >= 1"):
        resolve_config("configs/mpc_pendulum.yaml", ["model.value.hidden=16", "planner.gamma=0.95",
                                                     "model.value.rounds=0"])
