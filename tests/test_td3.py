"""TD3: target smoothing, the clipped double-Q target and the losses against plain loops, the delayed actor and
target steps, the deterministic actor's exploration noise, absorbing states, bitwise resume, config errors, and
learning Pendulum-v1 serially."""
from __future__ import annotations

import copy
import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from distirl.actors.runner import backend_kwargs
from distirl.cli import main
from distirl.config import ConfigError
from distirl.jobs.training import resolve_config
from distirl.nets.policy import PolicyConfig
from distirl.nets.squashed import DeterministicActor, make_policy
from distirl.rl.offpolicy import OffPolicyLearner, make_learner, policy_kind
from distirl.rl.td3 import (
    TD3,
    TD3Config,
    clipped_double_q_target,
    deterministic_actor_loss,
    smoothed_target_action,
    twin_critic_loss,
)
from tests.test_sac import pendulum_fragment

OBS = gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)


def actor(low: float = -2.0, high: float = 2.0, dim: int = 2, noise: float = 0.1) -> DeterministicActor:
    torch.manual_seed(0)
    return DeterministicActor(OBS, gym.spaces.Box(low, high, (dim,), np.float32), PolicyConfig(hidden=(8,)), noise)


def test_smoothed_target_action_against_a_loop():
    g = torch.Generator().manual_seed(1)
    center, scale = torch.tensor([0.0, 1.0]), torch.tensor([2.0, 0.5])
    mu = torch.rand((50, 2), generator=g) * 2 * scale - scale + center
    eps = torch.randn((50, 2), generator=g) * 3
    got = smoothed_target_action(mu, eps, 0.2, 0.5, center, scale)
    for i in range(50):
        for j in range(2):
            noise = min(max(0.2 * float(eps[i, j]), -0.5), 0.5) * float(scale[j])
            want = min(max(float(mu[i, j]) + noise, float(center[j] - scale[j])), float(center[j] + scale[j]))
            assert abs(float(got[i, j]) - want) < 1e-6


def test_target_and_losses_against_plain_loops():
    g = torch.Generator().manual_seed(2)
    r, q1n, q2n, q1, q2 = (torch.randn(20, generator=g) for _ in range(5))
    d = (torch.rand(20, generator=g) < 0.3).float()
    y = clipped_double_q_target(r, d, q1n, q2n, 0.9)
    for i in range(20):
        want = float(r[i]) + 0.9 * (1 - float(d[i])) * min(float(q1n[i]), float(q2n[i]))
        assert abs(float(y[i]) - want) < 1e-6
    want = sum((float(q1[i]) - float(y[i])) ** 2 + (float(q2[i]) - float(y[i])) ** 2 for i in range(20)) / 20
    assert abs(float(twin_critic_loss(q1, q2, y)) - want) < 1e-5
    assert abs(float(deterministic_actor_loss(q1)) + float(q1.mean())) < 1e-7


def test_actor_is_tanh_squashed_into_the_box_and_explores_with_the_configured_noise():
    a = actor(-1.0, 3.0, noise=0.05)                  # centre 1, half-range 2
    obs = np.random.default_rng(0).normal(size=(20_000, 3)).astype(np.float32)
    mu, lp, v = a.act(obs, deterministic=True)
    body = a.body(torch.as_tensor(obs)).detach().numpy()
    np.testing.assert_allclose(mu, 1.0 + 2.0 * np.tanh(body), rtol=1e-5, atol=1e-6)
    assert not lp.any() and not v.any()
    torch.manual_seed(3)
    noisy, _, _ = a.act(obs)
    assert noisy.min() >= -1.0 and noisy.max() <= 3.0
    inside = (np.abs(mu - 1.0) < 1.0).all(1)          # far from the bounds, the noise is not clipped
    std = (noisy - mu)[inside].std()
    assert abs(std - 0.05 * 2.0) < 0.005, std


def test_a_workers_actor_takes_the_learners_noise_with_the_weights():
    learner_actor = actor(noise=0.3)
    worker = make_policy(OBS, gym.spaces.Box(-2.0, 2.0, (2,), np.float32), PolicyConfig(hidden=(8,)),
                         policy_kind("td3"))
    assert isinstance(worker, DeterministicActor)
    worker.set_weights(learner_actor.get_weights())
    torch.testing.assert_close(worker.exploration_std, torch.full((2,), 0.6))


def batch(n: int = 16, absorbing: bool = False, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    d = 3 + int(absorbing)
    obs, next_obs = torch.randn((n, d), generator=g), torch.randn((n, d), generator=g)
    if absorbing:
        obs[:, -1], next_obs[:, -1] = 0.0, 0.0
        next_obs[: n // 4] = 0.0
        next_obs[: n // 4, -1] = 1.0                 # transitions into s_a
        obs[-2:], next_obs[-2:] = 0.0, 0.0
        obs[-2:, -1], next_obs[-2:, -1] = 1.0, 1.0   # its self-loops
    return {"obs": obs, "actions": torch.rand((n, 2), generator=g) * 4 - 2, "rewards": torch.randn(n, generator=g),
            "next_obs": next_obs, "terminated": torch.zeros(n)}


def test_actor_and_targets_move_only_every_policy_delay_critic_steps():
    td3 = TD3(actor(), TD3Config(policy_delay=3, tau=0.1), PolicyConfig(hidden=(8,)))
    start = copy.deepcopy(td3.actor.state_dict())
    start_target = copy.deepcopy(td3.critic_target.state_dict())
    for step in (1, 2):
        m = td3.update(batch(seed=step))
        assert "actor_loss" not in m
        for k, v in td3.actor.state_dict().items():
            torch.testing.assert_close(v, start[k], rtol=0, atol=0)
        for k, v in td3.critic_target.state_dict().items():
            torch.testing.assert_close(v, start_target[k], rtol=0, atol=0)
    m = td3.update(batch(seed=3))
    assert "actor_loss" in m and td3.critic_steps == 3
    moved = td3.actor.state_dict()
    assert any(not torch.equal(moved[k], start[k]) for k in start)
    critic = td3.critic.state_dict()
    for k, v in td3.critic_target.state_dict().items():          # theta' <- 0.9 theta'_0 + 0.1 theta_3
        torch.testing.assert_close(v, 0.9 * start_target[k] + 0.1 * critic[k])


def test_absorbing_targets_take_the_zero_action_and_the_actor_skips_absorbing_rows(monkeypatch):
    td3 = TD3(actor(), TD3Config(policy_delay=1), PolicyConfig(hidden=(8,)), absorbing=True)
    b = batch(absorbing=True)
    g = torch.Generator()
    g.set_state(td3.generator.get_state())
    eps = torch.randn((16, 2), generator=g)
    with torch.no_grad():
        a = smoothed_target_action(td3.actor_target(b["next_obs"][:, :-1]), eps, 0.2, 0.5, td3.actor.act_center,
                                   td3.actor.act_scale)
        a[b["next_obs"][:, -1] > 0.5] = 0.0          # s_a's zero action
        q1n, q2n = td3.critic_target(b["next_obs"], a)
        y = b["rewards"] + 0.99 * torch.min(q1n, q2n)
        q1, q2 = td3.critic(b["obs"], b["actions"])
        want = float(twin_critic_loss(q1, q2, y))
    seen = []

    def recording_loss(q1_pi: torch.Tensor) -> torch.Tensor:
        seen.append(len(q1_pi))
        return deterministic_actor_loss(q1_pi)
    monkeypatch.setattr("distirl.rl.td3.deterministic_actor_loss", recording_loss)
    m = td3.update(b)
    assert abs(m["critic_loss"] - want) < 1e-5
    assert seen == [14]                               # the two self-loop rows are left out


def small_learner() -> OffPolicyLearner:
    _, cfg = resolve_config("configs/td3_pendulum.yaml", ["td3.learning_starts=300", "td3.batch_size=32",
                                                          "learner.train_batch_size=100"])
    return make_learner(**backend_kwargs(cfg, 1)[0])


def test_checkpoint_resumes_bitwise(one_torch_thread):
    rng = np.random.default_rng(0)
    a = small_learner()
    for k in range(8):
        a.add(pendulum_fragment(50, 0, k, rng))
    a.update()
    b = small_learner()
    b.load_state(a.state())
    frag = pendulum_fragment(100, 0, 8, rng)
    for learner in (a, b):
        learner.add(frag)
        m = learner.update()
    for k, v in a.weights().items():
        np.testing.assert_array_equal(v, b.weights()[k], err_msg=k)
    assert a.gradient_steps == b.gradient_steps == 200 and a.algorithm.critic_steps == b.algorithm.critic_steps
    assert "actor_loss" in m and "alpha" not in m
    with pytest.raises(ValueError, match=r"not a checkpoint of an off-policy \(td3\) learner"):
        b.load_state_tree({k: v for k, v in a.state_tree().items() if k != "td3"})


def test_config_errors_name_the_setting():
    with pytest.raises(ConfigError, match="td3.policy_delay"):
        resolve_config("configs/td3_pendulum.yaml", ["td3.policy_delay=0"])
    with pytest.raises(ConfigError, match="td3.batch_size"):
        resolve_config("configs/td3_pendulum.yaml", ["td3.buffer_size=10"])
    with pytest.raises(ConfigError, match="learner.algorithm: sac"):      # a sac section TD3 would ignore
        resolve_config("configs/td3_pendulum.yaml", ["sac.lr=0.1"])
    with pytest.raises(ConfigError, match="job 'td3' needs learner.algorithm: td3"):
        resolve_config("configs/td3_pendulum.yaml", ["learner.algorithm=sac"])
    _, cfg = resolve_config("configs/dac_halfcheetah.yaml", ["learner.algorithm=td3"])     # DAC takes either learner
    assert cfg.learner.algorithm == "td3"


def test_td3_learns_pendulum_serially(tmp_path):
    rc = main(["--config", "configs/td3_pendulum.yaml", "--serial", "--no-progress", "--out", str(tmp_path)])
    assert rc == 0
    s = json.loads((tmp_path / "td3-pendulum" / "summary.json").read_text())
    assert s["best_eval_return"] >= -400, s          # a random policy scores about -1200
    assert s["env_steps"] <= 20_000
