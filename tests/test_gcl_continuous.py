"""Guided cost learning on continuous tasks: the mixture density and the importance-sampled log Z against plain
formulas, the discriminator loss against a plain loop, learning the expert's side of a toy problem, the job's wiring
(config, one learner only), and imitation on Pendulum-v1 against the same run with the reward never trained."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from distirl.cli import main
from distirl.data.demos import Transitions
from distirl.irl.adversarial import AdversarialConfig
from distirl.irl.gcl_continuous import GCLContinuous, GCLContinuousConfig, mixture_log_prob
from distirl.jobs.training import resolve_config


def test_mixture_log_prob_is_the_log_of_the_weighted_sum():
    log_pi, log_demo = torch.tensor([-1.0, -3.0, 0.5]), torch.tensor([-2.0, 0.0, -7.0])
    got = mixture_log_prob(log_pi, log_demo, 3, 1)
    want = [math.log(0.75 * math.exp(a) + 0.25 * math.exp(b)) for a, b in zip(log_pi.tolist(), log_demo.tolist())]
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-6)


def _toy(n: int, mean: float, seed: int) -> Transitions:
    """2-D states, 1-D actions around ``mean``; ``log_probs`` under the policy N(-0.5, 0.3^2)."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, 2)).astype(np.float32)
    act = (mean + 0.3 * rng.normal(size=(n, 1))).astype(np.float32)
    lp = (-0.5 * ((act[:, 0] + 0.5) / 0.3) ** 2 - math.log(0.3 * math.sqrt(2 * math.pi))).astype(np.float32)
    return Transitions(obs=obs, actions=act, next_obs=obs, done=np.zeros(n, bool), log_probs=lp)


def _learner(expert: Transitions, objective: str = "discriminator") -> GCLContinuous:
    cfg = GCLContinuousConfig(hidden=(32,), minibatch_size=128, lr=3e-3, objective=objective, demo_epochs=20)
    return GCLContinuous(obs_dim=2, act_dim=1, config=cfg, expert=expert,
                         schedule=AdversarialConfig(disc_updates=1), seed=0)


def test_losses_match_a_plain_loop_over_the_rows():
    expert, policy = _toy(40, 0.5, 1), _toy(60, -0.5, 2)
    gcl = _learner(expert)
    with torch.no_grad():
        loss, log_z, parts = gcl.losses(policy, expert)
    r = np.concatenate([parts["r_p"].numpy(), parts["r_e"].numpy()]).astype(np.float64)
    log_pi = np.concatenate([policy.log_probs, expert.log_probs]).astype(np.float64)
    with torch.no_grad():
        demo = gcl.demo
        obs = np.concatenate([policy.obs, expert.obs])
        acts = torch.as_tensor(np.concatenate([policy.actions, expert.actions]))
        log_demo = demo.log_prob(demo.distribution(demo.normalize(obs)), acts).numpy().astype(np.float64)
    n_p, n_e = 60, 40
    mu = [math.log((n_p * math.exp(a) + n_e * math.exp(b)) / (n_p + n_e)) for a, b in zip(log_pi, log_demo)]
    want_log_z = math.log(sum(math.exp(rj - mj) for rj, mj in zip(r, mu)) / len(r))
    assert float(log_z) == pytest.approx(want_log_z, rel=1e-4, abs=1e-4)
    sig = lambda x: 1.0 / (1.0 + math.exp(-x))  # noqa: E731
    d = [sig(rj - want_log_z - mj) for rj, mj in zip(r, mu)]
    want_loss = -sum(math.log(x) for x in d[n_p:]) / n_e - sum(math.log(1 - x) for x in d[:n_p]) / n_p
    assert float(loss) == pytest.approx(want_loss, rel=1e-4, abs=1e-4)


@pytest.mark.parametrize("objective", ["discriminator", "likelihood"])
def test_the_reward_learns_the_expert_side(objective):
    expert, policy = _toy(512, 0.5, 3), _toy(512, -0.5, 4)
    gcl = _learner(expert, objective)
    before = gcl.raw_reward(expert.obs, expert.actions, expert.next_obs, expert.done).mean() - \
        gcl.raw_reward(policy.obs, policy.actions, policy.next_obs, policy.done).mean()
    for _ in range(60):
        gcl.update(policy, lambda obs, act: (-0.5 * ((act[:, 0] + 0.5) / 0.3) ** 2
                                             - math.log(0.3 * math.sqrt(2 * math.pi))).astype(np.float32))
    after = gcl.raw_reward(expert.obs, expert.actions, expert.next_obs, expert.done).mean() - \
        gcl.raw_reward(policy.obs, policy.actions, policy.next_obs, policy.done).mean()
    assert abs(before) < 0.2 and after > 1.0, (before, after)


def test_the_job_resolves_and_refuses_a_learner_group():
    _, cfg = resolve_config("configs/gcl_invertedpendulum.yaml")
    assert cfg.job == "gcl_continuous" and cfg.gcl_continuous.objective == "discriminator"
    gcl = _learner(_toy(64, 0.5, 5))

    class Two:
        rank, world_size = 0, 2
    with pytest.raises(ValueError, match="learner group"):
        gcl.join(Two())


def _pendulum_best_score(tmp_path: Path, config: str, steps: int) -> float:
    rc = main(["--config", config, "--serial", "--no-progress", "--out", str(tmp_path),
               "--set", f"run.total_env_steps={steps}"])
    assert rc == 0
    (summary,) = tmp_path.glob("*/summary.json")
    return float(json.loads(summary.read_text())["best_normalized_score"])


@pytest.mark.slow
def test_gcl_imitates_pendulum_where_the_untrained_reward_does_not(tmp_path):
    """Seeds 0-2 pass 0.9 at 102,400 env steps (AMD EPYC, AVX-512); the budget is 1.6x that. The control's best
    evaluations are its first, near a random policy's (at most 0.131 in 600k steps)."""
    assert _pendulum_best_score(tmp_path / "gcl", "configs/gcl_pendulum.yaml", 163_840) >= 0.9
    assert _pendulum_best_score(tmp_path / "control", "configs/gcl_pendulum_untrained.yaml", 61_440) < 0.5
