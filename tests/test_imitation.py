"""Reward learners against closed forms (BCE, reward forms, gradient penalty, Gaussian KL, the dual
step on beta, AIRL's structured discriminator), BC on a linear expert, and the learner's hook."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from distirl.cli import main
from distirl.data.demos import Transitions
from distirl.envs.make import EnvConfig
from distirl.irl.airl import AIRL, AIRLConfig, airl_logits, shaped_reward
from distirl.irl.bc import BC, BCConfig, bc_loss
from distirl.irl.gail import GAIL, GAILConfig, accuracies, discriminator_loss, gail_reward, gradient_penalty
from distirl.irl.vail import VAIL, VAILConfig, beta_dual_update, bottleneck_loss, gaussian_kl_standard
from distirl.nets.policy import ActorCritic, PolicyConfig
from distirl.rl.learner import EvalConfig, Learner, LearnerConfig
from distirl.rl.ppo import PPOConfig
from distirl.rl.rollout import RolloutConfig, Sampler

@pytest.fixture(autouse=True)
def one_torch_thread():
    """Tiny networks: one thread avoids contention on this shared 2-core machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)



def sigmoid(x):
    return 1 / (1 + np.exp(-x))


def test_discriminator_loss_is_bce_with_policy_label_one():
    rng = np.random.default_rng(0)
    lp, le = rng.normal(size=50), rng.normal(size=70)
    want = -np.mean(np.log(sigmoid(lp))) - np.mean(np.log(1 - sigmoid(le)))
    got = discriminator_loss(torch.tensor(lp), torch.tensor(le)).item()
    assert got == pytest.approx(want, rel=1e-9)


def test_reward_forms_match_closed_forms_and_stay_finite():
    logits = torch.tensor([-30.0, -2.0, 0.0, 1.5, 30.0], dtype=torch.float64)
    d = sigmoid(logits.numpy())
    np.testing.assert_allclose(gail_reward(logits, "neg_log_d").numpy()[1:4], -np.log(d[1:4]), rtol=1e-10)
    np.testing.assert_allclose(gail_reward(logits, "logit").numpy()[1:4], np.log(1 - d[1:4]) - np.log(d[1:4]),
                               rtol=1e-8)
    assert torch.isfinite(gail_reward(logits, "neg_log_d")).all()
    # larger reward for the more expert-like (lower D) input, in both forms
    for form in ("neg_log_d", "logit"):
        r = gail_reward(logits, form).numpy()
        assert np.all(np.diff(r) < 0)


def test_accuracies_and_gradient_penalty_on_a_linear_logit():
    ea, pa = accuracies(torch.tensor([1.0, -1.0, 2.0, 3.0]), torch.tensor([-1.0, -2.0, 0.5]))
    assert (ea, pa) == (pytest.approx(2 / 3), 0.75)
    w = torch.tensor([0.5, -2.0, 1.0])
    gp = gradient_penalty(lambda x: x @ w + 3.0, torch.randn(10, 3))
    assert gp.item() == pytest.approx(float(w @ w), rel=1e-6)


def blobs(n: int, shift: float, seed: int) -> Transitions:
    rng = np.random.default_rng(seed)
    obs = (rng.normal(size=(n, 3)) + shift).astype(np.float32)
    act = np.tanh(rng.normal(size=(n, 2)) + shift).astype(np.float32)
    return Transitions(obs, act, obs + 0.1, np.zeros(n, bool))


@pytest.mark.parametrize("cls,cfg", [(GAIL, GAILConfig(hidden=(32, 32), lr=1e-2, grad_penalty=0.1)),
                                     (VAIL, VAILConfig(hidden=32, lr=1e-2, alpha_beta=1e-3))])
def test_discriminators_separate_expert_from_policy(cls, cfg):
    expert, policy = blobs(256, 1.0, 0), blobs(256, -1.0, 1)
    d = cls(obs_dim=3, act_dim=2, config=cfg, expert=expert)
    for _ in range(50):
        m = d.update(policy, expert)
    assert m["expert_acc"] > 0.9 and m["policy_acc"] > 0.9 and m["disc_loss"] < 1.0
    r_e = d.reward(expert.obs, expert.actions, expert.next_obs, expert.done)
    r_p = d.reward(policy.obs, policy.actions, policy.next_obs, policy.done)
    assert r_e.shape == (256,) and r_e.mean() > r_p.mean() + 1.0


def test_vail_kl_matches_closed_form_gaussian_kl():
    mu, logvar = torch.randn(20, 4), torch.randn(20, 4)
    ref = torch.distributions.kl_divergence(torch.distributions.Normal(mu, torch.exp(0.5 * logvar)),
                                            torch.distributions.Normal(0.0, 1.0)).sum(-1)
    np.testing.assert_allclose(gaussian_kl_standard(mu, logvar).numpy(), ref.numpy(), rtol=1e-5, atol=1e-6)
    assert torch.allclose(gaussian_kl_standard(torch.zeros(1, 4), torch.zeros(1, 4)), torch.zeros(1))


def test_beta_dual_step_direction_and_projection():
    assert beta_dual_update(1.0, kl=0.9, i_c=0.5, alpha_beta=0.1) == pytest.approx(1.04)   # KL above I_c: up
    assert beta_dual_update(1.0, kl=0.1, i_c=0.5, alpha_beta=0.1) == pytest.approx(0.96)   # below: down
    assert beta_dual_update(0.01, kl=0.0, i_c=0.5, alpha_beta=0.1) == 0.0                   # projected on >= 0
    lp, le, kp, ke = torch.randn(8), torch.randn(6), torch.rand(8), torch.rand(6)
    loss, kl = bottleneck_loss(lp, le, kp, ke, beta=0.3, i_c=0.5)
    assert kl.item() == pytest.approx(0.5 * (kp.mean() + ke.mean()).item())
    assert loss.item() == pytest.approx((discriminator_loss(lp, le) + 0.3 * (kl - 0.5)).item(), rel=1e-6)


def test_vail_beta_moves_and_persists_across_updates():
    expert, policy = blobs(256, 1.0, 0), blobs(256, -1.0, 1)
    cfg = VAILConfig(hidden=16, i_c=0.0, alpha_beta=0.5, minibatch_size=0)   # one step per update
    d = VAIL(obs_dim=3, act_dim=2, config=cfg, expert=expert)
    betas, kls = [], []
    for _ in range(3):
        m = d.update(policy, expert)
        betas.append(m["beta"])
        kls.append(m["kl"])
    expect, b = [], 0.0
    for kl in kls:                          # the dual recursion, continued across calls
        b = max(0.0, b + 0.5 * (kl - 0.0))
        expect.append(b)
    np.testing.assert_allclose(betas, expect, rtol=1e-6)
    assert betas[0] > 0 and betas[2] > betas[1] > betas[0]
    state = d.state()
    d2 = VAIL(obs_dim=3, act_dim=2, config=cfg, expert=expert)
    d2.load_state(state)
    assert d2.beta == d.beta


def test_airl_structured_discriminator_and_state_only_reward():
    g, h, hn = torch.randn(5), torch.randn(5), torch.randn(5)
    done = torch.tensor([0.0, 1.0, 0.0, 0.0, 1.0])
    f = shaped_reward(g, h, hn, done, 0.9)
    np.testing.assert_allclose(f.numpy(), (g + 0.9 * (1 - done) * hn - h).numpy(), rtol=1e-6)
    log_pi = torch.randn(5)
    d = torch.sigmoid(airl_logits(f, log_pi))
    np.testing.assert_allclose(d.numpy(), (f.exp() / (f.exp() + log_pi.exp())).numpy(), rtol=1e-5)

    expert, policy = blobs(256, 1.0, 0), blobs(256, -1.0, 1)
    expert = Transitions(expert.obs, expert.actions, expert.next_obs, expert.done, np.full(256, -1.0, np.float32))
    policy = Transitions(policy.obs, policy.actions, policy.next_obs, policy.done, np.full(256, -1.0, np.float32))
    airl = AIRL(obs_dim=3, act_dim=2, config=AIRLConfig(hidden=(32,), lr=1e-2, reward_form="g"), expert=expert)
    for _ in range(40):
        m = airl.update(policy, expert)
    assert m["expert_acc"] > 0.9 and m["policy_acc"] > 0.9
    r1 = airl.reward(expert.obs, expert.actions, expert.next_obs, expert.done)
    r2 = airl.reward(expert.obs, -expert.actions, expert.next_obs, expert.done)
    np.testing.assert_array_equal(r1, r2)   # g(s) ignores the action
    assert r1.mean() > airl.reward(policy.obs, policy.actions, policy.next_obs, policy.done).mean()
    soft = AIRL(obs_dim=3, act_dim=2, config=AIRLConfig(hidden=(32,), reward_form="softplus_f"), expert=expert)
    f_soft = soft.f(expert.obs, expert.next_obs, expert.done).detach().numpy()
    np.testing.assert_allclose(soft.reward(expert.obs, expert.actions, expert.next_obs, expert.done),
                               np.log1p(np.exp(f_soft)), rtol=1e-5)
    with pytest.raises(ValueError, match="log_probs"):
        airl.update(Transitions(policy.obs, policy.actions, policy.next_obs, policy.done), expert)


def test_bc_recovers_a_linear_expert():
    import gymnasium as gym

    rng = np.random.default_rng(0)
    obs = rng.normal(size=(2000, 3)).astype(np.float32) * 2 + 1
    W = np.array([[0.5, -0.3, 0.2], [0.1, 0.4, -0.5]], np.float32)
    acts = (obs @ W.T).astype(np.float32)
    expert = Transitions(obs, acts, obs, np.zeros(len(obs), bool))
    torch.manual_seed(0)
    pol = ActorCritic(gym.spaces.Box(-np.inf, np.inf, (3,)), gym.spaces.Box(-5, 5, (2,)), PolicyConfig(hidden=(32,)))
    untrained = BC(pol, BCConfig(epochs=0)).fit(expert)
    m = BC(pol, BCConfig(epochs=30, minibatch_size=128, lr=3e-3)).fit(expert)
    assert m["bc_action_error"] < 0.02 * untrained["bc_action_error"]
    np.testing.assert_allclose(pol.obs_rms.mean, obs.mean(0), rtol=1e-5)
    lp = torch.tensor([-1.0, -3.0])
    assert bc_loss(lp, torch.tensor([2.0, 2.0]), 0.5).item() == pytest.approx(2.0 - 1.0)


class FakeRewardLearner:
    """Records what the learner hands it; accuracies are set by the test."""

    needs_log_probs = False

    def __init__(self, acc: float):
        self.acc, self.updates, self.evaluations, self.seen_actions = acc, 0, 0, []

    def reward(self, obs, act, next_obs, done):
        self.seen_actions.append(act)
        return (2.0 * obs[:, 0] + act[:, 0]).astype(np.float32)

    def update(self, policy, expert):
        self.updates += 1
        self.seen_actions.append(policy.actions)
        return {"expert_acc": self.acc, "policy_acc": self.acc}

    def evaluate(self, policy, expert):
        self.evaluations += 1
        return {"expert_acc": self.acc, "policy_acc": self.acc}

    def state(self):
        return {}

    def load_state(self, state):
        pass


def hook_learner(fake, **learner_kw):
    env = EnvConfig(id="InvertedPendulum-v5", num_envs=2)
    pol = PolicyConfig(hidden=(8,), init_log_std=1.0)   # wide: many sampled actions fall outside [-3, 3]
    expert = Transitions(np.zeros((10, 4), np.float32), np.zeros((10, 1), np.float32),
                         np.zeros((10, 4), np.float32), np.zeros(10, bool))
    learner = Learner(env=env, policy=pol, ppo=PPOConfig(epochs=1), evaluation=EvalConfig(),
                      learner=LearnerConfig(train_batch_size=128, **learner_kw), reward_learner=lambda: fake,
                      expert=expert)
    sampler = Sampler(env=env, policy=pol, rollout=RolloutConfig(fragment_length=64), actor_id=0, seed=1)
    return learner, sampler


def test_learner_relabels_with_clipped_actions_and_applies_the_stop_rule():
    fake = FakeRewardLearner(acc=0.9)
    learner, sampler = hook_learner(fake, disc_updates=3, disc_stop_accuracy=0.8, disc_stop_permanent=True)
    try:
        frag = sampler.sample()
        learner.add(frag)
        m = learner.update()
        assert fake.updates == 3 and m["disc_trained"] == 1.0
        raw = frag.actions.reshape(-1, 1)
        assert np.abs(raw).max() > 3.0                     # some sampled actions exceed the bounds
        assert all(np.abs(a).max() <= 3.0 for a in fake.seen_actions)
        want = 2.0 * frag.obs.reshape(-1, 4)[:, 0] + np.clip(raw[:, 0], -3, 3)
        assert m["irl_reward_mean"] == pytest.approx(float(want.mean()), rel=1e-5)
        sampler.set_weights(learner.version, learner.weights())
        learner.add(sampler.sample())
        m2 = learner.update()                             # both accuracies were > 0.8: D is frozen for good
        assert fake.updates == 3 and m2["disc_trained"] == 0.0 and not learner.disc_active
    finally:
        sampler.close()


def test_learner_skip_rule_trains_only_below_threshold():
    fake = FakeRewardLearner(acc=0.9)
    learner, sampler = hook_learner(fake, disc_updates=2, disc_stop_accuracy=0.8, disc_stop_permanent=False)
    try:
        learner.add(sampler.sample())
        assert learner.update()["disc_trained"] == 0.0 and fake.updates == 0
        fake.acc = 0.5
        sampler.set_weights(learner.version, learner.weights())
        learner.add(sampler.sample())
        assert learner.update()["disc_trained"] == 1.0 and fake.updates == 2
    finally:
        sampler.close()


TINY = ["--serial", "--no-progress", "--set", "run.total_env_steps=4096", "--set", "learner.train_batch_size=2048",
        "--set", "eval.episodes=2", "--set", "eval.every_updates=1", "--set", "imitation.num_trajectories=3",
        "--set", "rollout.fragment_length=128"]


@pytest.mark.parametrize("job,algo", [("gail", "ppo"), ("vail", "trpo"), ("airl", "ppo")])
def test_imitation_job_end_to_end_writes_scores(tmp_path, job, algo):
    rc = main(["--config", "configs/gail_invertedpendulum.yaml", "--out", str(tmp_path), "--set", f"job={job}",
               "--set", f"learner.algorithm={algo}", "--set", "run.name=t", "--set", "imitation.bc_warm_start=true",
               "--set", "bc.epochs=1", *TINY])
    assert rc == 0
    s = json.loads((tmp_path / "t" / "summary.json").read_text())
    assert s["expert_return"] == pytest.approx(1000.0) and s["random_return"] < 50
    assert s["normalized_score"] == pytest.approx((s["eval_return"] - s["random_return"])
                                                  / (s["expert_return"] - s["random_return"]))
    assert 0 <= s["expert_acc"] <= 1 and 0 <= s["policy_acc"] <= 1
    if job == "vail":
        assert "kl" in s and s["beta"] >= 0
    assert (tmp_path / "t" / "learning_curve.png").is_file()
