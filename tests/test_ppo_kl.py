"""PPO's KL-penalised surrogate (Schulman et al. 2017, section 4): the closed-form KLs against torch's, the loss
against a plain loop, the adaptive-beta rule, the first step's gradient (the KL's is zero at pi_old), the reported KL
against an independent computation, and beta through checkpoints and rolled-back updates."""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch
from torch.distributions import Categorical, Normal, kl_divergence

from distirl.envs.make import EnvConfig
from distirl.nets.checkpoint import CheckpointError
from distirl.nets.policy import PolicyConfig, categorical_kl, gaussian_kl
from distirl.rl.learner import Learner, LearnerConfig
from distirl.rl.ppo import PPO, PPOConfig, adapt_kl_beta, kl_penalty_loss
from distirl.rl.rollout import RolloutConfig, Sampler

pytestmark = pytest.mark.usefixtures("one_torch_thread")
T, M = 32, 2


def test_closed_form_kls_equal_torchs():
    g = torch.Generator().manual_seed(0)
    mu_old, mu = torch.randn(50, 3, generator=g), torch.randn(50, 3, generator=g)
    ls_old, ls = torch.randn(3, generator=g) * 0.5, torch.randn(3, generator=g) * 0.5
    want = kl_divergence(Normal(mu_old, ls_old.exp()), Normal(mu, ls.exp())).sum(-1)
    torch.testing.assert_close(gaussian_kl(mu_old, ls_old, mu, ls), want, rtol=1e-5, atol=1e-6)
    lo, lg = torch.randn(50, 4, generator=g) * 2, torch.randn(50, 4, generator=g) * 2
    torch.testing.assert_close(categorical_kl(lo, lg), kl_divergence(Categorical(logits=lo), Categorical(logits=lg)),
                               rtol=1e-5, atol=1e-6)
    assert gaussian_kl(mu, ls, mu, ls).abs().max() < 1e-6 and categorical_kl(lg, lg).abs().max() < 1e-6


def test_kl_penalty_loss_matches_a_plain_loop():
    rng = np.random.default_rng(1)
    lp, old, adv, kl = (rng.normal(size=20) for _ in range(4))
    kl = np.abs(kl)
    beta = 0.7
    want = -sum(math.exp(lp[i] - old[i]) * adv[i] - beta * kl[i] for i in range(20)) / 20
    got = kl_penalty_loss(*(torch.tensor(a) for a in (lp, old, adv, kl)), beta)
    assert float(got) == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("kl,want", [(0.001, 0.5), (0.0066, 0.5), (0.0067, 1.0), (0.01, 1.0), (0.015, 1.0),
                                     (0.0151, 2.0), (0.5, 2.0), (float("nan"), 1.0)])
def test_beta_halves_below_d_targ_over_1_5_and_doubles_above_1_5_d_targ(kl, want):
    assert adapt_kl_beta(1.0, kl, 0.01) == want
    assert adapt_kl_beta(1.0, kl, 0.0) == 1.0           # d_targ 0: beta fixed


def ppo_learner(discrete: bool, **ppo) -> tuple[Learner, Sampler]:
    env = EnvConfig(id="CartPole-v1" if discrete else "Pendulum-v1", num_envs=M)
    policy = PolicyConfig(hidden=(16, 16))
    cfg = PPOConfig(objective="kl_penalty", epochs=3, minibatch_size=16, lr=3e-3, **ppo)
    learner = Learner(env=env, policy=policy, ppo=cfg, learner=LearnerConfig(train_batch_size=T * M), seed=0)
    sampler = Sampler(env=env, policy=policy, rollout=RolloutConfig(fragment_length=T), actor_id=0, seed=1)
    sampler.set_weights(0, learner.weights())
    return learner, sampler


@pytest.mark.parametrize("discrete", [True, False], ids=["cartpole", "pendulum"])
def test_the_first_steps_gradient_is_the_plain_surrogates(discrete):
    """At pi = pi_old the KL and its gradient are zero, so the penalised loss's gradient is that of -E[rho A]."""
    learner, sampler = ppo_learner(discrete, vf_coef=0.0)
    pol, f = learner.policy, sampler.sample()
    n = f.num_steps
    x = pol.normalize(f.obs.reshape(n, -1))
    acts = torch.as_tensor(f.actions.reshape(n, *f.actions.shape[2:]))
    old_lp, adv = torch.as_tensor(f.log_probs.reshape(-1)), torch.randn(n, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        old_out = pol.actor(x)
    old_ls = None if discrete else pol.log_std.detach().clone()
    lp, _ = pol.log_prob_entropy(x, acts)
    surrogate = -(torch.exp(lp - old_lp) * adv).mean()
    want = torch.autograd.grad(surrogate, list(pol.actor.parameters()))
    out = pol.actor(x)
    kl = pol.kl_from(old_out, old_ls, out)
    got = torch.autograd.grad(kl_penalty_loss(pol.log_prob_entropy_of(out, acts)[0], old_lp, adv, kl, 5.0),
                              list(pol.actor.parameters()))
    assert float(kl.detach().abs().max()) < 1e-6
    for a, b in zip(got, want):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("discrete", [True, False], ids=["cartpole", "pendulum"])
def test_the_reported_kl_is_the_updates_and_beta_follows_the_rule(discrete):
    learner, sampler = ppo_learner(discrete, kl_target=0.003)
    f = sampler.sample()
    before = copy.deepcopy(learner.policy)
    beta = learner.algorithm.kl_beta
    learner.add(f)
    metrics = learner.update()
    # pi_old: the weights before the update on the observations as the update normalised them (the statistics
    # take in the batch before the policy step)
    x = learner.policy.normalize(f.obs.reshape(f.num_steps, -1))
    with torch.no_grad():
        old, new = before.distribution(x), learner.policy.distribution(x)
        kl = kl_divergence(old, new)
        want = float((kl if discrete else kl.sum(-1)).mean())
    assert want > 1e-5, "the update must move the policy for this test"
    assert metrics["policy_kl"] == pytest.approx(want, rel=1e-4)
    assert metrics["kl_beta"] == beta and learner.algorithm.kl_beta == adapt_kl_beta(beta, want, 0.003)


def test_beta_survives_a_checkpoint_and_a_corrupt_one_is_refused():
    learner, sampler = ppo_learner(False, kl_target=0.003)
    learner.add(sampler.sample())
    learner.update()
    assert learner.algorithm.kl_beta != 1.0
    other, _ = ppo_learner(False, kl_target=0.003)
    other.load_state(learner.state())
    assert other.algorithm.kl_beta == learner.algorithm.kl_beta
    tree = learner.state_tree()
    tree["ppo"]["kl_beta"] = float("nan")
    with pytest.raises(CheckpointError, match="ppo.kl_beta"):
        other.load_state_tree(tree)


@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
def test_a_rolled_back_update_leaves_beta_as_it_was():
    import dataclasses
    learner, sampler = ppo_learner(True, kl_target=0.003)
    learner.add(sampler.sample())
    learner.update()
    beta = learner.algorithm.kl_beta
    f = sampler.sample()
    learner.add(dataclasses.replace(f, rewards=np.full_like(f.rewards, 3e38)))
    assert learner.update()["nonfinite_updates"] == 1
    assert learner.algorithm.kl_beta == beta


def test_the_objective_and_beta_are_checked():
    with pytest.raises(ValueError, match="ppo.objective"):
        PPOConfig(objective="klpen")
    for bad in (dict(kl_beta=0.0), dict(kl_beta=float("inf")), dict(kl_target=-1.0)):
        with pytest.raises(ValueError, match="ppo.kl_beta"):
            PPOConfig(**bad)
    assert isinstance(PPO, type)


def test_a_larger_fixed_beta_keeps_the_update_closer_to_pi_old():
    kls = []
    for beta in (0.01, 100.0):
        learner, sampler = ppo_learner(False, kl_beta=beta, kl_target=0.0)
        learner.add(sampler.sample())
        metrics = learner.update()
        assert learner.algorithm.kl_beta == beta            # d_targ 0: fixed
        kls.append(metrics["policy_kl"])
    assert kls[1] < 0.5 * kls[0], kls
