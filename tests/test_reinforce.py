"""REINFORCE against plain loops: the reward-to-go, the gradient of the loss on batches the learner builds
(GAE with lambda = 1) against per-step autograd over trajectories; config checks; learning CartPole serially."""
from __future__ import annotations

import csv
import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from distirl.config import ConfigError
from distirl.envs.make import EnvConfig
from distirl.nets.policy import ActorCritic, PolicyConfig
from distirl.rl.batch import fragments_to_batch
from distirl.rl.gae import gae
from distirl.rl.learner import Learner, LearnerConfig
from distirl.rl.ppo import PPOConfig
from distirl.rl.reinforce import (
    REINFORCE,
    ReinforceConfig,
    baseline_loss,
    policy_gradient_loss,
    reward_to_go,
)
from distirl.types import Batch, Fragment

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def reward_to_go_reference(r, term, trunc, gamma, nv):
    """Per-environment backward loop, one scalar at a time: restart at a terminal state, bootstrap with
    gamma * V(s') at a truncation or at the fragment's last step."""
    t_len, m = r.shape
    out = np.zeros((t_len, m))
    for j in range(m):
        g = 0.0
        for t in reversed(range(t_len)):
            if term[t, j]:
                g = 0.0
            elif trunc[t, j] or t == t_len - 1:
                g = nv[t, j]
            g = r[t, j] + gamma * g
            out[t, j] = g
    return out


@pytest.mark.parametrize("seed", range(5))
def test_reward_to_go_matches_reference_loop(seed):
    rng = np.random.default_rng(seed)
    t_len, m = 41, 3
    r, nv = rng.normal(size=(t_len, m)), rng.normal(size=(t_len, m))
    term, trunc = rng.random((t_len, m)) < 0.1, rng.random((t_len, m)) < 0.1
    np.testing.assert_allclose(reward_to_go(r, term, trunc, 0.95, nv),
                               reward_to_go_reference(r, term, trunc, 0.95, nv), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(reward_to_go(r, term, trunc, 0.95),
                               reward_to_go_reference(r, term, trunc, 0.95, np.zeros_like(r)), rtol=1e-5, atol=1e-5)


def test_reward_to_go_hand_computed():
    r = np.array([[1.0], [2.0], [3.0]])
    nv = np.full((3, 1), 10.0)
    none = np.zeros((3, 1), bool)
    # cut at the fragment's end: 3 + 0.5 * 10 = 8; 2 + 0.5 * 8 = 6; 1 + 0.5 * 6 = 4
    assert reward_to_go(r, none, none, 0.5, nv)[:, 0].tolist() == [4.0, 6.0, 8.0]
    # terminal last step: no bootstrap
    assert reward_to_go(r, np.array([[False], [False], [True]]), none, 0.5, nv)[:, 0].tolist() == [2.75, 3.5, 3.0]
    # a time limit at step 0 bootstraps there and starts a new episode
    assert reward_to_go(r, none, np.array([[True], [False], [False]]), 0.5, nv)[:, 0].tolist() == [6.0, 6.0, 8.0]


@pytest.mark.parametrize("seed", range(3))
def test_gae_with_lambda_one_is_reward_to_go_minus_baseline(seed):
    """What the learner's reuse of GAE rests on: with lambda = 1 the deltas telescope."""
    rng = np.random.default_rng(seed)
    t_len, m = 30, 4
    r, v = rng.normal(size=(t_len, m)), rng.normal(size=(t_len, m))
    term, trunc = rng.random((t_len, m)) < 0.1, rng.random((t_len, m)) < 0.1
    done = term | trunc
    nv = rng.normal(size=(t_len, m))
    nv[:-1] = np.where(done[:-1], nv[:-1], v[1:])        # s'_t = s_{t+1} inside an episode
    np.testing.assert_allclose(gae(r, v, nv, term, trunc, 0.9, 1.0) + v, reward_to_go(r, term, trunc, 0.9, nv),
                               rtol=1e-5, atol=1e-5)


def discrete_policy(seed: int = 0) -> ActorCritic:
    torch.manual_seed(seed)
    pol = ActorCritic(gym.spaces.Box(-1, 1, (3,), np.float32), gym.spaces.Discrete(3), PolicyConfig(hidden=(8,)))
    with torch.no_grad():  # a non-trivial output layer, so the gradient is not ~0
        pol.actor[-1].weight.normal_(0, 0.5)
    return pol


def gaussian_policy(seed: int = 0) -> ActorCritic:
    torch.manual_seed(seed)
    pol = ActorCritic(gym.spaces.Box(-1, 1, (3,), np.float32), gym.spaces.Box(-1, 1, (2,), np.float32),
                      PolicyConfig(hidden=(8,), init_log_std=-0.3))
    with torch.no_grad():
        pol.actor[-1].weight.normal_(0, 0.5)
    return pol


def episodes_fragment(pol: ActorCritic, rng: np.random.Generator, lengths: list[list[int]]) -> Fragment:
    """A (T, M) fragment whose column j holds whole episodes of ``lengths[j]`` steps, each ending terminated."""
    t_len, m = sum(lengths[0]), len(lengths)
    assert all(sum(col) == t_len for col in lengths)
    obs = rng.normal(size=(t_len, m, 3)).astype(np.float32)
    next_obs = np.concatenate([obs[1:], rng.normal(size=(1, m, 3)).astype(np.float32)])
    term = np.zeros((t_len, m), bool)
    for j, col in enumerate(lengths):
        term[np.cumsum(col) - 1, j] = True
    acts, lps, vals = pol.act(obs.reshape(t_len * m, 3))
    shape = (t_len, m) if pol.discrete else (t_len, m, pol.act_dim)
    return Fragment(obs=obs, next_obs=next_obs, actions=acts.reshape(shape), rewards=rng.normal(size=(t_len, m))
                    .astype(np.float32), terminated=term, truncated=np.zeros((t_len, m), bool),
                    log_probs=lps.reshape(t_len, m).astype(np.float32), values=vals.reshape(t_len, m),
                    episode_returns=np.zeros(0, np.float32), episode_lengths=np.zeros(0, np.int64),
                    policy_version=0, actor_id=0, seq=0)


@pytest.mark.parametrize("make_policy", [discrete_policy, gaussian_policy], ids=["categorical", "gaussian"])
@pytest.mark.parametrize("baseline", [True, False])
def test_loss_gradient_matches_per_step_loop_over_trajectories(make_policy, baseline):
    """-grad of the loss on the learner's batch (GAE, lambda = 1) == 1/N sum_i sum_t grad log pi (G_t - b(s_t))
    computed step by step, times N / (number of steps)."""
    pol = make_policy()
    algo = REINFORCE(pol, ReinforceConfig(baseline=baseline))
    rng = np.random.default_rng(1)
    lengths = [[5, 9, 3, 7], [12, 4, 8], [24]]              # column j: whole episodes, 24 steps each
    frag = episodes_fragment(pol, rng, lengths)
    gamma = 0.9
    batch = fragments_to_batch([frag], pol, gamma, 1.0)
    params = algo.actor_params

    x = pol.normalize(batch.obs)
    loss, _, _ = algo.policy_loss(x, torch.as_tensor(batch.actions), torch.as_tensor(batch.advantages))
    got = torch.autograd.grad(loss, params)

    total = [torch.zeros_like(p) for p in params]
    num_traj = 0
    for j, col in enumerate(lengths):
        start = 0
        for length in col:
            steps = range(start, start + length)
            g = 0.0
            rtg = {}
            for t in reversed(steps):                          # G_t by hand
                g = float(frag.rewards[t, j]) + gamma * g
                rtg[t] = g
            for t in steps:
                s = pol.normalize(frag.obs[t, j][None])
                with torch.no_grad():
                    b = float(pol.value(s)[0])
                if not baseline:
                    assert b == 0.0
                lp = pol.log_prob(pol.distribution(s), torch.as_tensor(frag.actions[t, j][None]))[0]
                for acc, gr in zip(total, torch.autograd.grad(lp, params)):
                    acc += gr * (rtg[t] - b)
            num_traj += 1
            start += length
    n_steps = len(batch)
    for p_got, p_ref in zip(got, total):
        np.testing.assert_allclose((-p_got * n_steps / num_traj).numpy(), (p_ref / num_traj).numpy(),
                                   rtol=1e-5, atol=1e-5)


def test_policy_gradient_loss_hand_computed():
    lp = torch.tensor([-1.0, -2.0], requires_grad=True)
    adv = torch.tensor([3.0, -1.0])
    loss = policy_gradient_loss(lp, adv)
    assert loss.item() == pytest.approx(-(-3.0 + 2.0) / 2)
    loss.backward()
    assert lp.grad.tolist() == [-1.5, 0.5]
    assert baseline_loss(torch.tensor([1.0, 3.0]), torch.tensor([0.0, 1.0])).item() == pytest.approx(2.5)


def random_batch(pol: ActorCritic, n: int = 256) -> Batch:
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(n, 3)).astype(np.float32)
    acts, lps, vals = pol.act(obs)
    adv = np.where(acts == 0, 1.0, -1.0).astype(np.float32)  # favours action 0
    return Batch(obs=obs, actions=acts, log_probs=lps.astype(np.float32), advantages=adv,
                 returns=(adv + 2.0).astype(np.float32), values=vals.astype(np.float32))


def test_update_raises_the_favoured_action_and_fits_the_baseline():
    pol = discrete_policy()
    algo = REINFORCE(pol, ReinforceConfig(lr=1e-2, vf_lr=1e-2, vf_iters=50))
    batch = random_batch(pol)
    x = pol.normalize(batch.obs)
    with torch.no_grad():
        p0 = pol.distribution(x).probs[:, 0].mean().item()
        v_err0 = baseline_loss(pol.value(x), torch.as_tensor(batch.returns)).item()
    m = algo.update(batch)
    with torch.no_grad():
        p1 = pol.distribution(x).probs[:, 0].mean().item()
    assert p1 > p0
    assert m["value_loss"] < 0.5 * v_err0
    assert {"policy_loss", "entropy", "approx_kl", "grad_norm", "value_loss"} <= set(m)


def test_without_baseline_the_critic_is_zero_and_untouched():
    pol = discrete_policy()
    algo = REINFORCE(pol, ReinforceConfig(baseline=False))
    critic = [p.detach().clone() for p in pol.critic.parameters()]
    m = algo.update(random_batch(pol))
    assert all(torch.equal(a, b) for a, b in zip(critic, pol.critic.parameters()))
    assert torch.count_nonzero(pol.value(torch.randn(16, 3))) == 0
    assert "value_loss" not in m


def test_max_grad_norm_caps_the_policy_step():
    pol = discrete_policy()
    algo = REINFORCE(pol, ReinforceConfig(baseline=False, max_grad_norm=1e-3, normalize_advantages=False))
    m = algo.update(random_batch(pol))             # no baseline steps after the policy step: its gradients stay
    norm = torch.sqrt(sum((p.grad ** 2).sum() for p in algo.actor_params))
    assert m["grad_norm"] > 1e-2 and norm.item() == pytest.approx(1e-3, rel=1e-3)


def test_learner_checkpoint_round_trip_with_reinforce():
    env = EnvConfig(id="CartPole-v1", num_envs=2)
    kw = dict(env=env, policy=PolicyConfig(), ppo=PPOConfig(),
              learner=LearnerConfig(algorithm="reinforce", train_batch_size=64), reinforce=ReinforceConfig(vf_iters=3))
    a = Learner(**kw)
    assert isinstance(a.algorithm, REINFORCE) and a.lam == 1.0 and a.gamma == ReinforceConfig().gamma
    rng = np.random.default_rng(0)
    frag = Fragment(obs=rng.normal(size=(32, 2, 4)).astype(np.float32),
                    next_obs=rng.normal(size=(32, 2, 4)).astype(np.float32),
                    actions=rng.integers(0, 2, (32, 2)), rewards=np.ones((32, 2), np.float32),
                    terminated=np.zeros((32, 2), bool), truncated=np.zeros((32, 2), bool),
                    log_probs=np.full((32, 2), -0.69, np.float32), values=np.zeros((32, 2), np.float32),
                    episode_returns=np.zeros(0, np.float32), episode_lengths=np.zeros(0, np.int64),
                    policy_version=0, actor_id=0, seq=0)
    assert a.add(frag) and a.ready()
    a.update()
    b = Learner(**kw)
    b.load_state(a.state())
    assert b.version == 1
    assert str(a.algorithm.optimizer.state_dict()) == str(b.algorithm.optimizer.state_dict())


@pytest.mark.parametrize("kwargs, key", [
    (dict(lr=0.0), "reinforce.lr"), (dict(vf_lr=-1e-3), "reinforce.vf_lr"), (dict(gamma=0.0), "reinforce.gamma"),
    (dict(gamma=1.5), "reinforce.gamma"), (dict(vf_iters=0), "reinforce.vf_iters"),
    (dict(ent_coef=-0.1), "reinforce.ent_coef"), (dict(max_grad_norm=-1.0), "reinforce.max_grad_norm"),
])
def test_config_validation_names_the_key(kwargs, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        ReinforceConfig(**kwargs)


def test_config_file_errors_name_the_key():
    from distirl.jobs.training import resolve_config

    with pytest.raises(ConfigError, match=r"reinforce\.lr"):
        resolve_config("configs/cartpole_reinforce.yaml", ["reinforce.lr=0"])
    with pytest.raises(ConfigError, match=r"job 'reinforce' needs learner\.algorithm: reinforce"):
        resolve_config("configs/cartpole_reinforce.yaml", ["learner.algorithm=ppo"])
    with pytest.raises(ConfigError) as info:                 # the section PPO does not use
        resolve_config("configs/cartpole_ppo.yaml", ["reinforce.lr=0.01"])
    assert "section 'reinforce'" in str(info.value) and "learner.algorithm: reinforce" in str(info.value)
    with pytest.raises(ConfigError, match="section 'ppo'"):  # and the other way round
        resolve_config("configs/cartpole_reinforce.yaml", ["ppo.lr=0.01"])
    _, cfg = resolve_config("configs/cartpole_reinforce.yaml")
    assert cfg.learner.algorithm == "reinforce" and cfg.eval.target_return == 475


@pytest.mark.slow
def test_reinforce_learns_cartpole_serially(tmp_path):
    """The shipped config at 50k steps with the target stop off (about 25 s on one core). Measured on an AMD EPYC
    (AVX2 only), seeds 0-9: greedy evaluation 500 on every seed (each reached >= 475 by 24.6k steps), last
    training return 318-363 (seed 0: 325.7). The bars leave 100 and 68 of margin; a random policy scores about
    22 (docs/notes/test_margins.md). Evaluation draws no training randomness: evaluating every 12 updates
    (and at the end) instead of every 2 leaves the training curve as it is."""
    from distirl.cli import main

    rc = main(["--config", "configs/cartpole_reinforce.yaml", "--serial", "--no-progress", "--out", str(tmp_path),
               "--set", "eval.target_return=100000", "--set", "run.total_env_steps=50000",
               "--set", "eval.every_updates=12"])
    assert rc == 0
    folder = tmp_path / "cartpole-reinforce"
    summary = json.loads((folder / "summary.json").read_text())
    rows = [r for r in csv.DictReader((folder / "metrics.csv").open()) if r.get("train_return")]
    assert float(rows[-1]["train_return"]) >= 250, rows[-1]["train_return"]
    assert summary["eval_return"] >= 400
