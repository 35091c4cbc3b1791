"""SAC: the squashed-Gaussian density, the losses against plain loops, the replay buffer against a list, the
replay-ratio rule, checkpoints that resume bitwise, config errors, and learning Pendulum-v1 serially and on Ray."""
from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from distirl.actors.runner import backend_kwargs, make_backend
from distirl.cli import main
from distirl.config import ConfigError
from distirl.jobs.training import resolve_config
from distirl.nets.policy import PolicyConfig
from distirl.nets.squashed import SquashedGaussianActor
from distirl.rl.offpolicy import OffPolicyLearner, gradient_steps_owed, make_learner
from distirl.rl.offpolicy_config import halved_lr, polyak_update
from distirl.rl.replay import ReplayBuffer
from distirl.rl.sac import actor_loss, critic_loss, soft_bellman_target, temperature_loss
from distirl.types import Fragment

OBS = gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)


def actor(low: float = -2.0, high: float = 2.0, dim: int = 1) -> SquashedGaussianActor:
    torch.manual_seed(0)
    return SquashedGaussianActor(OBS, gym.spaces.Box(low, high, (dim,), np.float32), PolicyConfig(hidden=(8,)))


def test_squashed_log_prob_is_the_change_of_variables_density():
    pi = actor(-2.0, 2.0, dim=2)
    obs = torch.randn(64, 3)
    a, log_prob = (x.detach() for x in pi(obs, generator=torch.Generator().manual_seed(1)))
    with torch.no_grad():
        h = pi.body(obs)
        mu, std = pi.mu(h), pi.log_std(h).clamp(-20, 2).exp()
    for i in range(64):                                       # plain loop in float64, one dimension at a time
        ref = 0.0
        for j in range(2):
            u = math.atanh(float(a[i, j]) / 2.0)
            m, s = float(mu[i, j]), float(std[i, j])
            ref += -0.5 * ((u - m) / s) ** 2 - math.log(s) - 0.5 * math.log(2 * math.pi)
            ref -= math.log(2.0 * (1.0 - math.tanh(u) ** 2))      # |da/du| = scale * (1 - tanh^2)
        assert float(log_prob[i]) == pytest.approx(ref, abs=2e-3)
    assert float(a.abs().max()) <= 2.0


def test_squashed_density_integrates_to_one_over_the_box():
    pi = actor(-1.0, 3.0)
    obs = torch.randn(1, 3)
    with torch.no_grad():
        h = pi.body(obs)
        mu, std = float(pi.mu(h)), float(pi.log_std(h).clamp(-20, 2).exp())
    grid = np.linspace(-1 + 1e-6, 3 - 1e-6, 200_001)
    u = np.arctanh((grid - 1.0) / 2.0)
    density = np.exp(-0.5 * ((u - mu) / std) ** 2) / (std * math.sqrt(2 * math.pi)) / (2.0 * (1 - np.tanh(u) ** 2))
    assert np.trapezoid(density, grid) == pytest.approx(1.0, abs=1e-3)
    # and the module's log-density at a sampled point is the same function
    a, lp = (x.detach() for x in pi(obs, generator=torch.Generator().manual_seed(3)))
    ua = math.atanh((float(a) - 1.0) / 2.0)
    ref = (-0.5 * ((ua - mu) / std) ** 2 - math.log(std * math.sqrt(2 * math.pi))
           - math.log(2 * (1 - math.tanh(ua) ** 2)))
    assert float(lp) == pytest.approx(ref, abs=2e-3)


def test_losses_against_plain_loops():
    g = torch.Generator().manual_seed(0)
    r, d = torch.randn(16, generator=g), (torch.rand(16, generator=g) < 0.3).float()
    q1n, q2n, lpn = (torch.randn(16, generator=g) for _ in range(3))
    alpha, gamma = torch.tensor(0.2), 0.97
    y = soft_bellman_target(r, d, q1n, q2n, lpn, alpha, gamma)
    for i in range(16):
        soft_v = min(float(q1n[i]), float(q2n[i])) - 0.2 * float(lpn[i])
        assert float(y[i]) == pytest.approx(float(r[i]) + gamma * (1 - float(d[i])) * soft_v, abs=1e-5)
    q1, q2 = torch.randn(16, generator=g), torch.randn(16, generator=g)
    ref = 0.5 * sum((float(q1[i]) - float(y[i])) ** 2 + (float(q2[i]) - float(y[i])) ** 2 for i in range(16)) / 16
    assert float(critic_loss(q1, q2, y)) == pytest.approx(ref, rel=1e-5)
    lp = torch.randn(16, generator=g)
    ref = sum(0.2 * float(lp[i]) - min(float(q1[i]), float(q2[i])) for i in range(16)) / 16
    assert float(actor_loss(q1, q2, lp, alpha)) == pytest.approx(ref, rel=1e-5)


def test_temperature_rises_when_entropy_is_below_target():
    log_alpha = torch.zeros((), requires_grad=True)
    temperature_loss(log_alpha, torch.full((8,), 2.0), target_entropy=-1.0).backward()   # entropy -2 < -1
    assert float(log_alpha.grad) == pytest.approx(-1.0)                                   # -(log pi + H) = -(2 - 1)
    log_alpha.grad = None
    temperature_loss(log_alpha, torch.full((8,), -3.0), target_entropy=-1.0).backward()  # entropy 3 > -1
    assert float(log_alpha.grad) == pytest.approx(4.0)


def test_polyak_update_closed_form():
    src, tgt = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    before = [p.detach().clone() for p in tgt.parameters()]
    polyak_update(tgt, src, 0.1)
    for b, t, s in zip(before, tgt.parameters(), src.parameters()):
        torch.testing.assert_close(t, 0.9 * b + 0.1 * s)


def test_replay_buffer_is_a_ring_of_the_newest_transitions():
    rng = np.random.default_rng(0)
    buf, ref, total = ReplayBuffer(50, 2, 1), [], 0
    for _ in range(30):
        n = int(rng.integers(1, 70))                    # chunks both smaller and larger than the capacity
        obs = rng.normal(size=(n, 2)).astype(np.float32)
        rows = [(obs[i], np.float32(i)) for i in range(n)]
        buf.add(obs, np.zeros((n, 1), np.float32), np.arange(n, dtype=np.float32), obs + 1, np.zeros(n, np.float32))
        ref.extend(rows)
        total += n
    ref = ref[-50:]
    state = buf.state()
    oldest_first = (state["cursor"] + np.arange(50)) % 50
    np.testing.assert_array_equal(state["obs"][oldest_first], np.stack([o for o, _ in ref]))
    np.testing.assert_array_equal(state["rewards"][oldest_first], np.array([r for _, r in ref]))
    assert len(buf) == 50 and state["added"] == total
    sample = buf.sample(1000, np.random.default_rng(1))
    assert sample["index"].min() >= 0 and sample["index"].max() < 50
    np.testing.assert_array_equal(sample["next_obs"], sample["obs"] + 1)
    back = ReplayBuffer(50, 2, 1)
    back.load_state(state)
    for f in ("obs", "rewards", "next_obs"):
        np.testing.assert_array_equal(back.state()[f], state[f])
    for rng_seed in (5, 6):                 # the same sampled indices mean the same rows after a restore
        a, b = buf.sample(64, np.random.default_rng(rng_seed)), back.sample(64, np.random.default_rng(rng_seed))
        np.testing.assert_array_equal(a["obs"], b["obs"])
    small = ReplayBuffer(20, 2, 1)          # another capacity: the newest 20, oldest first
    small.load_state(state)
    kept = small.state()
    np.testing.assert_array_equal(kept["rewards"][(kept["cursor"] + np.arange(20)) % 20],
                                  np.array([r for _, r in ref[-20:]]))
    with pytest.raises(ValueError, match="field 'obs'"):
        ReplayBuffer(50, 3, 1).load_state(state)


@pytest.mark.parametrize("capacity,added", [(50, 30), (50, 173)])       # not yet full, and wrapped round
def test_replay_sample_from_the_newest_rows_only(capacity, added):
    buf, labels = ReplayBuffer(capacity, 1, 1), np.arange(added, dtype=np.float32)
    for chunk in np.array_split(labels, 7):
        buf.add(chunk[:, None], np.zeros((len(chunk), 1), np.float32), chunk, chunk[:, None], np.zeros(len(chunk)))
    held = labels[-capacity:]                           # what a plain list of the newest rows holds
    for newest in (1, 10, 29):
        got = buf.sample(2000, np.random.default_rng(3), newest=newest)["rewards"]
        assert set(got.tolist()) == set(held[-newest:].tolist())    # every one of the newest, nothing older
    plain, whole = buf.sample(64, np.random.default_rng(4)), buf.sample(64, np.random.default_rng(4), newest=10**6)
    np.testing.assert_array_equal(plain["index"], whole["index"])  # a window of the whole buffer is the plain draw
    np.testing.assert_array_equal(plain["index"], buf.sample(64, np.random.default_rng(4), newest=0)["index"])


def test_gradient_steps_owed_counts_steps_past_learning_starts():
    assert gradient_steps_owed(0, 100, 150, 1.0) == 0
    assert gradient_steps_owed(100, 200, 150, 1.0) == 50
    assert gradient_steps_owed(200, 300, 150, 0.5) == 50


def pendulum_fragment(steps: int, actor_id: int, seq: int, rng: np.random.Generator) -> Fragment:
    obs = rng.normal(size=(steps, 1, 3)).astype(np.float32)
    return Fragment(obs=obs, next_obs=obs + 0.1, actions=rng.uniform(-2, 2, (steps, 1, 1)).astype(np.float32),
                    rewards=rng.normal(size=(steps, 1)).astype(np.float32), terminated=np.zeros((steps, 1), bool),
                    truncated=np.zeros((steps, 1), bool), log_probs=np.zeros((steps, 1), np.float32),
                    values=np.zeros((steps, 1), np.float32), episode_returns=np.zeros(0, np.float32),
                    episode_lengths=np.zeros(0, np.int64), policy_version=0, actor_id=actor_id, seq=seq)


def small_learner(ratio: float = 0.5, *overrides: str) -> OffPolicyLearner:
    _, cfg = resolve_config("configs/sac_pendulum.yaml", ["sac.learning_starts=300", f"sac.updates_per_step={ratio}",
                                                          "sac.batch_size=32", "learner.train_batch_size=100",
                                                          *overrides])
    return make_learner(**backend_kwargs(cfg, 1)[0])


@pytest.mark.parametrize("sizes", [[50] * 20, [7, 93, 31, 200, 5, 64, 150, 400]])
def test_replay_ratio_holds_whatever_the_fragment_sizes(sizes, one_torch_thread):
    learner, rng = small_learner(0.5), np.random.default_rng(0)
    for k, n in enumerate(sizes):
        learner.add(pendulum_fragment(n, k % 3, k, rng))
        if learner.ready():
            learner.update()
    learner.update()
    assert learner.gradient_steps == int(0.5 * (sum(sizes) - 300))


def test_halved_lr_is_a_staircase():
    assert [halved_lr(1e-3, k, 100) for k in (0, 99, 100, 199, 200, 450)] == [1e-3, 1e-3, 5e-4, 5e-4, 2.5e-4, 6.25e-5]
    assert halved_lr(1e-3, 10**9, 0) == 1e-3


def test_actor_lr_halves_by_gradient_step_and_the_critics_keep_theirs(one_torch_thread):
    learner, rng = small_learner(1.0, "sac.actor_lr_halving=120", "sac.lr=0.001"), np.random.default_rng(0)
    seen: list[float] = []
    step = learner.algorithm.update
    learner.algorithm.update = lambda b: (seen.append(learner.algorithm.actor_opt.param_groups[0]["lr"]), step(b))[1]
    for k in range(12):                     # 600 steps: 300 gradient steps after 300 random ones
        learner.add(pendulum_fragment(50, 0, k, rng))
        if learner.ready():
            metrics = learner.update()
    assert seen == [halved_lr(1e-3, i, 120) for i in range(300)] and seen[-1] == 2.5e-4
    assert metrics["actor_lr"] == 2.5e-4
    assert learner.algorithm.critic_opt.param_groups[0]["lr"] == 1e-3


def test_checkpoint_resumes_bitwise(one_torch_thread):
    rng = np.random.default_rng(0)
    a = small_learner(1.0)
    for k in range(8):
        a.add(pendulum_fragment(50, 0, k, rng))
    a.update()
    data = a.state()
    b = small_learner(1.0)
    b.load_state(data)
    frag = pendulum_fragment(100, 0, 8, rng)
    for learner in (a, b):
        learner.add(frag)
        learner.update()
    for k, v in a.weights().items():
        np.testing.assert_array_equal(v, b.weights()[k], err_msg=k)
    assert a.gradient_steps == b.gradient_steps == 200 and len(b.buffer) == 500


def test_config_errors_name_the_setting(tmp_path, capsys):
    with pytest.raises(ConfigError, match="sac.batch_size"):
        resolve_config("configs/sac_pendulum.yaml", ["sac.buffer_size=10"])
    with pytest.raises(ConfigError, match="sac.actor_lr_halving"):
        resolve_config("configs/sac_pendulum.yaml", ["sac.actor_lr_halving=-1"])
    with pytest.raises(ConfigError, match="job 'sac' needs learner.algorithm: sac"):
        resolve_config("configs/sac_pendulum.yaml", ["learner.algorithm=ppo"])
    with pytest.raises(ConfigError, match="learner.algorithm: sac"):          # a sac section PPO would ignore
        resolve_config("configs/cartpole_ppo.yaml", ["sac.lr=0.1"])
    with pytest.raises(ConfigError, match="with learner.algorithm: sac use job: dac"):
        resolve_config("configs/gail_hopper.yaml", ["learner.algorithm=sac"])
    rc = main(["--config", "configs/sac_pendulum.yaml", "--serial", "--out", str(tmp_path), "--no-progress",
               "--set", "env.id=CartPole-v1"])
    assert rc == 2 and "needs a flat Box action space" in capsys.readouterr().err


def test_sac_learns_pendulum_serially(tmp_path):
    rc = main(["--config", "configs/sac_pendulum.yaml", "--serial", "--no-progress", "--out", str(tmp_path)])
    assert rc == 0
    s = json.loads((tmp_path / "sac-pendulum" / "summary.json").read_text())
    assert s["best_eval_return"] >= -400, s          # a random policy scores about -1200
    assert s["env_steps"] <= 20_000


@pytest.mark.ray
def test_sac_on_ray_keeps_the_replay_ratio(ray_session, one_torch_thread):
    _, cfg = resolve_config("configs/sac_pendulum.yaml", ["sac.learning_starts=500", "learner.train_batch_size=200",
                                                          "sac.batch_size=32", "eval.asynchronous=false"])
    backend = make_backend(cfg, num_workers=2, serial=False, address=None)
    try:
        for _ in range(6):
            metrics = backend.train_step()
            backend.broadcast()
    finally:
        backend.close()
    steps = int(metrics["env_steps"])
    assert metrics["policy_version"] == 6 and steps >= 1200
    assert metrics["gradient_steps"] == steps - 500          # one gradient step per received step past warm-up
    assert metrics["dropped_stale"] == 0 and metrics["dropped_messages"] == 0
