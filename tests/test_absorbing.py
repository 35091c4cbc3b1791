"""Absorbing states and discriminator-actor-critic: the transition rewrite against a plain loop, the return after
a termination in GAE, the reward learner wrapper, subsampled demonstrations, DAC's config rules, its replay
buffer, and DAC learning InvertedPendulum-v5 from 4 subsampled trajectories."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from distirl.actors.runner import backend_kwargs
from distirl.cli import main
from distirl.config import ConfigError
from distirl.data.demos import Transitions, load_demos
from distirl.irl.absorbing import AbsorbingRewardLearner, absorbing_value, with_absorbing
from distirl.irl.adversarial import AdversarialConfig
from distirl.irl.gail import GAIL, GAILConfig
from distirl.jobs import imitation as im
from distirl.jobs.training import resolve_config
from distirl.nets.policy import ActorCritic, PolicyConfig
from distirl.rl.batch import fragments_to_batch
from distirl.rl.offpolicy import make_learner
from distirl.types import Fragment


def transitions(done: list[bool], d: int = 3, act_dim: int = 2) -> Transitions:
    n = len(done)
    obs = np.arange(n * d, dtype=np.float32).reshape(n, d) + 1
    return Transitions(obs=obs, actions=np.full((n, act_dim), 0.5, np.float32), next_obs=obs + 100,
                       done=np.array(done), log_probs=np.linspace(-1, -2, n).astype(np.float32))


def test_with_absorbing_matches_a_plain_loop():
    t = transitions([False, True, False, False, True])
    ref_obs, ref_next, ref_act, ref_lp = [], [], [], []
    absorbing = [0.0, 0.0, 0.0, 1.0]
    for i in range(len(t)):
        ref_obs.append(list(t.obs[i]) + [0.0])
        ref_act.append(list(t.actions[i]))
        ref_lp.append(float(t.log_probs[i]))
        if t.done[i]:
            ref_next.append(absorbing)
            ref_obs.append(absorbing)
            ref_next.append(absorbing)
            ref_act.append([0.0, 0.0])
            ref_lp.append(0.0)
        else:
            ref_next.append(list(t.next_obs[i]) + [0.0])
    out = with_absorbing(t)
    np.testing.assert_array_equal(out.obs, np.array(ref_obs, np.float32))
    np.testing.assert_array_equal(out.next_obs, np.array(ref_next, np.float32))
    np.testing.assert_array_equal(out.actions, np.array(ref_act, np.float32))
    np.testing.assert_allclose(out.log_probs, ref_lp)
    assert not out.done.any() and len(out) == 7
    assert len(with_absorbing(transitions([False, False]))) == 2


def one_env_fragment(rewards: list[float], terminated: list[bool], truncated: list[bool]) -> Fragment:
    t = len(rewards)
    obs = np.random.default_rng(0).normal(size=(t, 1, 4)).astype(np.float32)
    return Fragment(obs=obs, next_obs=obs + 1, actions=np.zeros((t, 1, 1), np.float32),
                    rewards=np.array(rewards, np.float32)[:, None], terminated=np.array(terminated)[:, None],
                    truncated=np.array(truncated)[:, None], log_probs=np.zeros((t, 1), np.float32),
                    values=np.zeros((t, 1), np.float32), episode_returns=np.zeros(0, np.float32),
                    episode_lengths=np.zeros(0, np.int64), policy_version=0, actor_id=0, seq=0)


def test_gae_bootstraps_the_absorbing_value_after_a_termination():
    import gymnasium as gym
    import torch

    policy = ActorCritic(gym.spaces.Box(-np.inf, np.inf, (4,)), gym.spaces.Box(-1, 1, (1,)), PolicyConfig(hidden=(8,)))
    rewards, term, trunc = [1.0, 2.0, 0.5, 1.5, -1.0], [False, True, False, False, True], [False] * 5
    f = one_env_fragment(rewards, term, trunc)
    gamma, lam, v_abs = 0.9, 0.8, 7.0
    batch = fragments_to_batch([f], policy, gamma, lam, terminal_value=v_abs)
    with torch.no_grad():
        v = policy.value(policy.normalize(f.obs[:, 0])).numpy()
        nv = policy.value(policy.normalize(f.next_obs[:, 0])).numpy()
    ref, running = [0.0] * 5, 0.0
    for t in range(4, -1, -1):                      # plain loop: a termination bootstraps V(s_a), cuts the trace
        boot = v_abs if term[t] else nv[t]
        delta = rewards[t] + gamma * boot - v[t]
        running = delta + (0.0 if term[t] else gamma * lam * running)
        ref[t] = running
    np.testing.assert_allclose(batch.advantages, ref, rtol=1e-5, atol=1e-5)
    plain = fragments_to_batch([f], policy, gamma, lam)                  # without: no bootstrap at termination
    assert plain.advantages[1] == pytest.approx(2.0 - v[1], abs=1e-5)


def pendulum_expert() -> Transitions:
    return load_demos("data/demos/invertedpendulum-v5.npz").head(2).transitions()


def wrapped_gail(expert: Transitions) -> AbsorbingRewardLearner:
    make = lambda obs_dim, expert: GAIL(obs_dim=obs_dim, act_dim=1, config=GAILConfig(reward_form="logit"),  # noqa: E731
                                        expert=expert, schedule=AdversarialConfig(absorbing=True))
    return AbsorbingRewardLearner(make, expert=expert, obs_dim=4, obs_clip=10.0)


def test_reward_learner_scores_a_termination_as_the_step_into_the_absorbing_state():
    expert = pendulum_expert()
    rl = wrapped_gail(expert)
    assert len(rl.inner.expert) == len(expert) + int(expert.done.sum())
    t = transitions([False, True, False], d=4, act_dim=1)
    r = rl.reward(t.obs, t.actions, t.next_obs, t.done)
    aug = with_absorbing(t)                         # rows 0, 1 (into s_a), 3 of the augmented set
    r_aug = rl.reward_augmented(aug.obs, aug.actions, aug.next_obs)
    np.testing.assert_allclose(r, r_aug[[0, 1, 3]], rtol=1e-6)
    r_abs = rl.absorbing_reward()
    assert r_aug[2] == pytest.approx(r_abs)          # the self-loop row
    assert rl.terminal_value(0.99) == pytest.approx(r_abs / 0.01) == pytest.approx(absorbing_value(r_abs, 0.99))
    metrics = rl.update(t)
    assert np.isfinite(metrics["disc_loss"])


@pytest.mark.parametrize("normalize", [True, False])
def test_discriminator_inputs_are_standardised_by_the_expert_or_raw(normalize):
    expert = pendulum_expert()
    x = np.array([[0.3, -2.0, 40.0, 0.01]], np.float32)       # 40: beyond the clip either way
    gail = GAIL(obs_dim=4, act_dim=1, config=GAILConfig(normalize_inputs=normalize, obs_clip=10.0), expert=expert)
    ref = (x - expert.obs.mean(0)) / np.maximum(expert.obs.std(0), 1e-3) if normalize else x
    np.testing.assert_allclose(gail.norm(x).numpy(), np.clip(ref, -10, 10), rtol=1e-5)
    make = lambda obs_dim, expert: GAIL(obs_dim=obs_dim, act_dim=1, expert=expert,  # noqa: E731
                                        config=GAILConfig(normalize_inputs=normalize, obs_clip=10.0))
    rl = AbsorbingRewardLearner(make, expert=expert, obs_dim=4, obs_clip=10.0, normalize_inputs=normalize)
    aug = np.append(x, [[1.0]], 1)                  # the indicator scaled to the clip in both forms
    np.testing.assert_allclose(rl.inner.norm(aug).numpy(), np.append(np.clip(ref, -10, 10), [[10.0]], 1), rtol=1e-5)


def test_subsampled_demonstrations_keep_every_kth_step_of_each_trajectory():
    demos = load_demos("data/demos/hopper-v5.npz").head(4)
    full = demos.transitions()
    sub = demos.transitions(20, seed=3)
    starts = np.r_[0, np.cumsum(demos.lengths)[:-1]]
    rng, keep = np.random.default_rng(3), []
    for s, t in zip(starts, demos.lengths):         # plain loop over trajectories
        first = int(rng.integers(20))
        keep += [s + i for i in range(first, t, 20)]
    np.testing.assert_array_equal(sub.obs, full.obs[keep])
    np.testing.assert_array_equal(sub.next_obs, full.next_obs[keep])
    np.testing.assert_array_equal(sub.actions, full.actions[keep])
    assert abs(len(sub) - len(full) / 20) <= 4


def test_dac_config_rules_name_the_setting():
    with pytest.raises(ConfigError, match="job 'dac' needs learner.algorithm: sac"):
        resolve_config("configs/dac_invertedpendulum.yaml", ["learner.algorithm=ppo"])
    with pytest.raises(ConfigError, match="with learner.algorithm: sac use job: dac"):
        resolve_config("configs/gail_hopper.yaml", ["learner.algorithm=sac"])
    with pytest.raises(ConfigError, match="imitation.bc_warm_start"):
        resolve_config("configs/dac_invertedpendulum.yaml", ["imitation.bc_warm_start=true"])
    with pytest.raises(ConfigError, match="imitation.subsample"):
        resolve_config("configs/dac_invertedpendulum.yaml", ["imitation.subsample=0"])
    with pytest.raises(ConfigError, match="sac.reward_rows and sac.reward_window must be >= 0"):
        resolve_config("configs/dac_invertedpendulum.yaml", ["sac.reward_rows=-1"])
    with pytest.raises(ConfigError, match="sac.reward_rows and sac.reward_window must be >= 0"):
        resolve_config("configs/dac_invertedpendulum.yaml", ["sac.reward_window=-5"])
    with pytest.raises(ConfigError, match="job: vail"):                  # dac's discriminator is GAIL's
        resolve_config("configs/dac_invertedpendulum.yaml", ["vail.lr=0.1"])


def test_dac_replay_buffer_holds_augmented_rows_and_relabels_them(one_torch_thread):
    _, cfg = resolve_config("configs/dac_invertedpendulum.yaml", ["sac.learning_starts=0", "sac.batch_size=16",
                                                                 "learner.train_batch_size=50"])
    expert = pendulum_expert()
    factory = lambda: im.make_reward_learner("dac", obs_dim=4, act_dim=1, discrete=False, config=cfg.gail,  # noqa: E731
                                             schedule=cfg.adversarial, expert=expert, seed=0)
    learner = make_learner(**backend_kwargs(cfg, 1, dict(reward_learner=factory))[0])
    f = one_env_fragment([1.0] * 50, [i % 10 == 9 for i in range(50)], [False] * 50)
    learner.add(f)
    assert learner.buffer.obs.shape[1] == 5 and len(learner.buffer) == 55        # 5 terminations, 5 self-loops
    assert learner.env_steps == 50
    b = learner.minibatch()
    assert not np.allclose(b["rewards"].numpy(), 1.0)                             # the env's reward is never used
    metrics = learner.update()
    assert metrics["gradient_steps"] == 50 and np.isfinite(metrics["disc_loss"]) and np.isfinite(metrics["critic_loss"])


@pytest.mark.slow
def test_dac_imitates_inverted_pendulum_from_four_subsampled_trajectories(tmp_path):
    rc = main(["--config", "configs/dac_invertedpendulum.yaml", "--serial", "--no-progress", "--out", str(tmp_path),
               "--set", "run.total_env_steps=20000"])
    assert rc == 0
    s = json.loads((tmp_path / "dac-invertedpendulum" / "summary.json").read_text())
    assert s["demo_transitions"] == 4 * 1000 and 190 <= s["expert_transitions"] <= 210
    assert s["best_normalized_score"] >= 0.9, s


def dac_learner_recording_policy_rows(sets: list[str]) -> tuple[object, list[Transitions]]:
    """A DAC learner of the InvertedPendulum config with ``sets``, and the list that collects the policy rows of
    each discriminator step it takes."""
    _, cfg = resolve_config("configs/dac_invertedpendulum.yaml", ["sac.learning_starts=0", "sac.batch_size=16",
                                                                 "learner.train_batch_size=50", *sets])
    factory = lambda: im.make_reward_learner("dac", obs_dim=4, act_dim=1, discrete=False, config=cfg.gail,  # noqa: E731
                                             schedule=cfg.adversarial, expert=pendulum_expert(), seed=0)
    learner = make_learner(**backend_kwargs(cfg, 1, dict(reward_learner=factory))[0])
    inner, seen = learner.reward_learner.inner, []
    step = inner.train_step

    def recorded(policy, expert, weight=1.0):
        seen.append(policy)
        return step(policy, expert, weight)

    inner.train_step = recorded
    return learner, seen


@pytest.mark.parametrize("rows,steps", [(0, 2), (120, 4)])
def test_dac_discriminator_trains_on_sac_reward_rows_of_replay(one_torch_thread, rows, steps):
    learner, seen = dac_learner_recording_policy_rows(["gail.minibatch_size=32", f"sac.reward_rows={rows}"])
    learner.add(one_env_fragment([1.0] * 50, [False] * 50, [False] * 50))
    learner.update()
    sizes = [len(p) for p in seen]
    assert len(sizes) == steps and sum(sizes) == (rows or 50) and max(sizes) == 32   # minibatches of 32 over them


def test_dac_discriminator_takes_its_policy_rows_from_the_newest_reward_window(one_torch_thread):
    learner, seen = dac_learner_recording_policy_rows(["sac.reward_rows=400", "sac.reward_window=50"])
    old, new = (one_env_fragment([1.0] * 50, [False] * 50, [False] * 50) for _ in range(2))
    learner.add(old)
    learner.add(dataclasses.replace(new, obs=new.obs + 100.0, next_obs=new.next_obs + 100.0))
    learner.update()
    rows = np.concatenate([p.obs[:, 0] for p in seen])
    assert len(rows) == 400 and rows.min() > 90.0                  # none of the older fragment's rows
