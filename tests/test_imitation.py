"""Reward learners against closed forms (BCE, reward forms, gradient penalty, Gaussian KL, the dual
step on beta, AIRL's structured discriminator), BC on a linear expert, the adversarial schedule
(passes, minibatches, stop rule), the learner's hook, one meaning of ``done``, and checkpoints."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from distirl.cli import main
from distirl.data.demos import Transitions
from distirl.envs.make import EnvConfig
from distirl.irl.adversarial import AdversarialConfig, AdversarialRewardLearner, minibatches
from distirl.irl.airl import AIRL, AIRLConfig, airl_logits, shaped_reward
from distirl.irl.bc import BC, BCConfig, bc_loss
from distirl.irl.gail import (
    GAIL,
    GAILConfig,
    accuracies,
    discriminator_loss,
    gail_reward,
    gradient_penalty,
    interpolate_gradient_penalty,
)
from distirl.irl.vail import VAIL, VAILConfig, beta_dual_update, bottleneck_loss, gaussian_kl_standard
from distirl.nets.policy import ActorCritic, PolicyConfig
from distirl.rl.batch import reward_transitions
from distirl.rl.evaluation import EvalConfig
from distirl.rl.learner import Learner, LearnerConfig
from distirl.rl.ppo import PPOConfig
from distirl.rl.rollout import RolloutConfig, Sampler
from distirl.types import Fragment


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


def test_interpolate_penalty_against_closed_forms_and_a_plain_loop():
    w = torch.tensor([0.5, -2.0, 1.0])
    xe, xp, u = torch.randn(10, 3), torch.randn(10, 3) + 2.0, torch.rand(10, 1)
    linear = interpolate_gradient_penalty(lambda x: x @ w + 3.0, xe, xp, u)
    assert linear.item() == pytest.approx((float(w.norm()) - 1) ** 2, rel=1e-6)   # the gradient is w everywhere
    quadratic = interpolate_gradient_penalty(lambda x: 0.5 * (x ** 2).sum(-1), xe, xp, u)   # gradient = x^
    loop = np.mean([(float(np.linalg.norm(u[i, 0] * xe[i] + (1 - u[i, 0]) * xp[i])) - 1) ** 2 for i in range(10)])
    assert quadratic.item() == pytest.approx(loop, rel=1e-5)
    with pytest.raises(ValueError, match="grad_penalty_form"):
        GAILConfig(grad_penalty_form="both")


def blobs(n: int, shift: float, seed: int) -> Transitions:
    rng = np.random.default_rng(seed)
    obs = (rng.normal(size=(n, 3)) + shift).astype(np.float32)
    act = np.tanh(rng.normal(size=(n, 2)) + shift).astype(np.float32)
    return Transitions(obs, act, obs + 0.1, np.zeros(n, bool))


@pytest.mark.parametrize("cls,cfg", [(GAIL, GAILConfig(hidden=(32, 32), lr=1e-2, grad_penalty=0.1)),
                                     (GAIL, GAILConfig(hidden=(32, 32), lr=1e-2, grad_penalty=0.1,
                                                       grad_penalty_form="interpolates")),
                                     (VAIL, VAILConfig(hidden=32, lr=1e-2, alpha_beta=1e-3))])
def test_discriminators_separate_expert_from_policy(cls, cfg):
    expert, policy = blobs(256, 1.0, 0), blobs(256, -1.0, 1)
    d = cls(obs_dim=3, act_dim=2, config=cfg, expert=expert)
    for _ in range(50):
        m = d.update(policy)
    assert m["expert_acc"] > 0.9 and m["policy_acc"] > 0.9 and m["disc_loss"] < 1.0 and m["disc_trained"] == 1.0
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
        m = d.update(policy)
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
    policy = Transitions(policy.obs, policy.actions, policy.next_obs, policy.done, np.full(256, -1.0, np.float32))
    log_pi = lambda obs, act: np.full(len(obs), -1.0, np.float32)   # noqa: E731
    airl = AIRL(obs_dim=3, act_dim=2, config=AIRLConfig(hidden=(32,), lr=1e-2, reward_form="g"), expert=expert)
    for _ in range(40):
        m = airl.update(policy, log_pi)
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
        airl.update(Transitions(policy.obs, policy.actions, policy.next_obs, policy.done), log_pi)
    with pytest.raises(ValueError, match="log_prob"):
        airl.update(policy)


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


EXPERT = Transitions(np.zeros((10, 4), np.float32), np.zeros((10, 1), np.float32), np.zeros((10, 4), np.float32),
                     np.zeros(10, bool))


class FakeDiscriminator(AdversarialRewardLearner):
    """Counts its gradient steps and records what it is handed; accuracies are set by the test."""

    def __init__(self, acc: float, schedule: AdversarialConfig, minibatch_size: int = 0):
        super().__init__(expert=EXPERT, schedule=schedule, minibatch_size=minibatch_size, normalize_reward=False,
                         seed=0)
        self.acc, self.steps, self.sizes, self.seen_actions = acc, 0, [], []

    def train_step(self, policy, expert, weight=1.0):
        self.steps += 1
        self.sizes.append((len(policy), len(expert)))
        self.seen_actions.append(policy.actions)
        return {"disc_loss": float(self.steps)}

    def evaluate(self, policy, expert):
        return {"expert_acc": self.acc, "policy_acc": self.acc}

    def raw_reward(self, obs, act, next_obs, done):
        self.seen_actions.append(act)
        return (2.0 * obs[:, 0] + act[:, 0]).astype(np.float32)

    def network_state(self):
        return {"steps": self.steps}

    def load_network_state(self, state):
        self.steps = state["steps"]

    def to(self, device):
        pass


def test_minibatches_cover_the_policy_batch_once_with_equal_expert_draws():
    pairs = list(minibatches(10, 3, 4, np.random.default_rng(0)))
    assert [len(p) for p, _ in pairs] == [4, 4, 2] and [len(e) for _, e in pairs] == [4, 4, 2]
    assert sorted(np.concatenate([p for p, _ in pairs]).tolist()) == list(range(10))
    assert all(((e >= 0) & (e < 3)).all() for _, e in pairs)
    assert [len(p) for p, _ in minibatches(10, 3, 0, np.random.default_rng(0))] == [10]


def test_schedule_runs_passes_of_minibatch_steps_and_reports_the_last_pass():
    d = FakeDiscriminator(0.5, AdversarialConfig(disc_updates=2), minibatch_size=4)
    m = d.update(Transitions(np.zeros((10, 4), np.float32), np.zeros((10, 1), np.float32),
                             np.zeros((10, 4), np.float32), np.zeros(10, bool)))
    assert d.steps == 6 and d.sizes == [(4, 4), (4, 4), (2, 2)] * 2
    assert m == {"disc_loss": 5.0, "expert_acc": 0.5, "policy_acc": 0.5, "disc_trained": 1.0}   # mean of steps 4-6


def hook_learner(fake, batch_size: int = 128):
    env = EnvConfig(id="InvertedPendulum-v5", num_envs=2)
    pol = PolicyConfig(hidden=(8,), init_log_std=1.0)   # wide: many sampled actions fall outside [-3, 3]
    learner = Learner(env=env, policy=pol, ppo=PPOConfig(epochs=1, minibatch_size=min(64, batch_size)),
                      evaluation=EvalConfig(), learner=LearnerConfig(train_batch_size=batch_size),
                      reward_learner=lambda: fake)
    sampler = Sampler(env=env, policy=pol, rollout=RolloutConfig(fragment_length=64), actor_id=0, seed=1)
    return learner, sampler


def test_learner_relabels_with_clipped_actions_and_applies_the_stop_rule():
    fake = FakeDiscriminator(0.9, AdversarialConfig(disc_updates=3, stop_accuracy=0.8, stop_permanent=True))
    learner, sampler = hook_learner(fake)
    try:
        frag = sampler.sample()
        learner.add(frag)
        m = learner.update()
        assert fake.steps == 3 and m["disc_trained"] == 1.0
        raw = frag.actions.reshape(-1, 1)
        assert np.abs(raw).max() > 3.0                     # some sampled actions exceed the bounds
        assert all(np.abs(a).max() <= 3.0 for a in fake.seen_actions)
        want = 2.0 * frag.obs.reshape(-1, 4)[:, 0] + np.clip(raw[:, 0], -3, 3)
        assert m["irl_reward_mean"] == pytest.approx(float(want.mean()), rel=1e-5)
        sampler.set_weights(learner.version, learner.weights())
        learner.add(sampler.sample())
        m2 = learner.update()                             # both accuracies were > 0.8: D is frozen for good
        assert fake.steps == 3 and m2["disc_trained"] == 0.0 and not fake.active
    finally:
        sampler.close()


def test_learner_skip_rule_trains_only_below_threshold():
    fake = FakeDiscriminator(0.9, AdversarialConfig(disc_updates=2, stop_accuracy=0.8, stop_permanent=False))
    learner, sampler = hook_learner(fake)
    try:
        learner.add(sampler.sample())
        assert learner.update()["disc_trained"] == 0.0 and fake.steps == 0
        fake.acc = 0.5
        sampler.set_weights(learner.version, learner.weights())
        learner.add(sampler.sample())
        assert learner.update()["disc_trained"] == 1.0 and fake.steps == 2 and fake.active
    finally:
        sampler.close()


def fragment_with_episode_ends(seed: int = 0) -> Fragment:
    """T=8 steps of M=2 InvertedPendulum envs with terminal steps and time-limit truncations."""
    rng = np.random.default_rng(seed)
    t, m = 8, 2
    terminated, truncated = np.zeros((t, m), bool), np.zeros((t, m), bool)
    terminated[2, 0] = terminated[6, 1] = True
    truncated[4, 0] = truncated[3, 1] = truncated[7, 0] = True
    f32 = lambda *shape: rng.normal(size=shape).astype(np.float32)   # noqa: E731
    return Fragment(obs=f32(t, m, 4), next_obs=f32(t, m, 4), actions=f32(t, m, 1), rewards=np.ones((t, m), np.float32),
                    terminated=terminated, truncated=truncated, log_probs=f32(t, m), values=f32(t, m),
                    episode_returns=np.ones(5, np.float32), episode_lengths=np.ones(5, np.int64),
                    policy_version=0, actor_id=0, seq=0)


class RecordingAIRL(AIRL):
    """AIRL that keeps the batch it trained on, the ``done`` flags it relabelled with and the rewards it gave."""

    def update(self, batch, log_prob=None):
        self.trained_on, self.relabel_done = batch, []
        return super().update(batch, log_prob)

    def raw_reward(self, obs, act, next_obs, done):
        self.relabel_done.append(np.asarray(done).copy())
        self.relabelled = super().raw_reward(obs, act, next_obs, done)
        return self.relabelled


def test_done_is_terminated_in_training_and_relabelling_alike():
    frag = fragment_with_episode_ends()
    expert = reward_transitions(fragment_with_episode_ends(seed=1))
    airl = RecordingAIRL(obs_dim=4, act_dim=1, config=AIRLConfig(hidden=(16,), gamma=0.9), expert=expert)
    learner, sampler = hook_learner(airl, batch_size=16)
    sampler.close()
    learner.add(frag)
    learner.update()
    trained = airl.trained_on
    terminated = frag.terminated.reshape(-1)
    np.testing.assert_array_equal(trained.done, terminated)      # a truncation is not a terminal state
    np.testing.assert_array_equal(np.concatenate(airl.relabel_done), trained.done)
    with torch.no_grad():                                       # the f in D's logit is the reward the policy gets
        f_trained = (airl.logits(trained) + torch.as_tensor(trained.log_probs)).numpy()
    relabelled = airl.relabelled
    np.testing.assert_allclose(relabelled, f_trained, rtol=1e-5, atol=1e-6)
    cut = frag.truncated.reshape(-1)
    f_if_cut_were_terminal = airl.reward(trained.obs, trained.actions, trained.next_obs, terminated | cut)
    assert np.abs(f_if_cut_were_terminal - relabelled)[cut].min() > 1e-4   # the test can tell the two apart


@pytest.mark.parametrize("name", ["gail", "vail", "airl"])
def test_reward_learner_checkpoint_round_trip(name):
    from distirl.jobs.imitation import make_reward_learner

    cfg = {"gail": GAILConfig(hidden=(8,), normalize_reward=True), "vail": VAILConfig(hidden=8),
           "airl": AIRLConfig(hidden=(8,))}[name]
    expert = reward_transitions(fragment_with_episode_ends(seed=1))
    build = lambda seed: make_reward_learner(name, obs_dim=4, act_dim=1, discrete=False, config=cfg,   # noqa: E731
                                             schedule=AdversarialConfig(), expert=expert, seed=seed)
    learner, sampler = hook_learner(build(0), batch_size=16)
    sampler.close()
    learner.add(fragment_with_episode_ends())
    learner.update()
    learner.reward_learner.active = False                       # as if the permanent stop had fired
    other, sampler = hook_learner(build(5), batch_size=16)
    sampler.close()
    other.load_state(learner.state())
    t = reward_transitions(fragment_with_episode_ends(seed=2))
    assert not other.reward_learner.active
    np.testing.assert_array_equal(other.reward_learner.reward(t.obs, t.actions, t.next_obs, t.done),
                                  learner.reward_learner.reward(t.obs, t.actions, t.next_obs, t.done))


TINY = ["--serial", "--no-progress", "--set", "run.total_env_steps=4096", "--set", "learner.train_batch_size=2048",
        "--set", "eval.episodes=2", "--set", "eval.every_updates=1", "--set", "imitation.num_trajectories=3",
        "--set", "rollout.fragment_length=128"]


@pytest.mark.parametrize("job,algo", [("gail", "ppo"), ("vail", "trpo"), ("airl", "ppo")])
def test_imitation_job_end_to_end_writes_scores(tmp_path, job, algo):
    raw = yaml.safe_load(Path("configs/gail_invertedpendulum.yaml").read_text())
    for section in ("ppo", "trpo", "gail", "vail", "airl"):     # a section the job does not use is an error
        if section not in (algo, job):
            raw.pop(section, None)
    config = str(tmp_path / "config.yaml")
    Path(config).write_text(yaml.safe_dump(raw))
    rc = main(["--config", config, "--out", str(tmp_path), "--set", f"job={job}",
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


def test_steps_to_target_are_the_evaluated_policys():
    from distirl.jobs.imitation import scores

    rows = [{"step": 1000, "eval_return": 10.0}, {"step": 2000},
            {"step": 3000, "eval_return": 95.0, "eval_env_steps": 2000, "wall_s": 7.0},   # logged an update late
            {"step": 4000, "eval_return": 99.0}]
    out = scores(rows, rand=0.0, expert=100.0)
    assert out["steps_to_0.9"] == 2000 and out["wall_s_to_0.9"] == 7.0
    assert out["best_normalized_score"] == pytest.approx(0.99)
    assert scores(rows[:2] + rows[3:], rand=0.0, expert=100.0)["steps_to_0.9"] == 4000   # serial rows: their step
