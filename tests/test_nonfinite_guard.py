"""Hostile magnitudes and non-finite updates: fragments above the admission bound are rejected, ones just under it
train without overflow, and an update that goes non-finite anyway is rolled back bit for bit and counted."""
from __future__ import annotations

import copy
import dataclasses
import logging

import numpy as np
import pytest
import torch

from distirl.actors.runner import backend_kwargs
from distirl.envs.make import EnvConfig
from distirl.jobs.training import resolve_config
from distirl.nets.policy import PolicyConfig
from distirl.rl.admission import AdmissionGate, FragmentSpec
from distirl.rl.batch import reward_transitions
from distirl.rl.gae import gae
from distirl.rl.learner import Learner, LearnerConfig
from distirl.rl.offpolicy import OffPolicyLearner, make_learner
from distirl.rl.ppo import PPOConfig
from distirl.rl.reinforce import ReinforceConfig
from distirl.rl.trpo import TRPOConfig
from distirl.types import Fragment

T, M = 16, 2
BOUND = FragmentSpec(obs_shape=(4,), action_shape=(), num_actions=2, num_envs=M, fragment_length=T,
                     num_actors=1).max_abs


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)        # tiny networks on a busy 2-core machine
    yield
    torch.set_num_threads(n)


def env_of(discrete: bool) -> EnvConfig:
    return EnvConfig(id="CartPole-v1" if discrete else "Pendulum-v1", num_envs=M)


def spec_of(discrete: bool) -> FragmentSpec:
    return FragmentSpec(obs_shape=(4,) if discrete else (3,), action_shape=() if discrete else (1,),
                        num_actions=2 if discrete else 0, num_envs=M, fragment_length=T, num_actors=1)


def fragment(discrete: bool, seq: int, scale: float = 1.0, **changes) -> Fragment:
    """An honest-looking fragment; ``scale`` multiplies observations, Box actions, rewards and values (episode
    returns by ``scale * 1e3``)."""
    rng = np.random.default_rng(seq)
    obs_dim = 4 if discrete else 3
    sign = np.where(rng.random((T, M)) < 0.5, -1.0, 1.0)

    def big(shape):
        return (scale * np.clip(rng.normal(size=shape), -1, 1)).astype(np.float32)

    f = dict(obs=big((T, M, obs_dim)), next_obs=big((T, M, obs_dim)),
             actions=rng.integers(0, 2, (T, M)).astype(np.int64) if discrete else big((T, M, 1)),
             rewards=(scale * sign * 0.999).astype(np.float32), terminated=rng.random((T, M)) < 0.1,
             truncated=np.zeros((T, M), bool), log_probs=np.full((T, M), -0.69, np.float32),
             values=(-scale * sign * 0.999).astype(np.float32),
             episode_returns=np.array([scale * 999.0], np.float32), episode_lengths=np.array([5], np.int64),
             policy_version=0, actor_id=0, seq=seq)
    f.update(changes)
    return Fragment(**f)


def on_policy(algorithm: str = "ppo", discrete: bool = True) -> Learner:
    return Learner(env=env_of(discrete), policy=PolicyConfig(hidden=(16, 16)),
                   ppo=PPOConfig(epochs=2, minibatch_size=8), trpo=TRPOConfig(vf_iters=3, cg_iters=3),
                   reinforce=ReinforceConfig(), learner=LearnerConfig(algorithm=algorithm, train_batch_size=T * M),
                   seed=0)


def train_state(learner) -> dict:
    """Everything an update may change, copied: weights (with normaliser statistics), optimiser states."""
    opts = getattr(learner.algorithm, "optimizer", None)
    algo = learner.algorithm.state() if isinstance(learner, OffPolicyLearner) else {"optimizer": opts.state_dict()}
    return copy.deepcopy({"weights": learner.weights(), "algorithm": algo})


def assert_same_tree(a, b, path="") -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            assert_same_tree(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same_tree(x, y, f"{path}/{i}")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), path
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=path)
    else:
        assert a == b, path


def test_the_audits_3e38_reward_fragment_is_rejected_out_of_range():
    gate = AdmissionGate(spec_of(True))
    f = fragment(True, seq=0)
    poisoned = dataclasses.replace(f, rewards=np.full((T, M), 3e38, np.float32))
    assert not gate.admit(poisoned, learner_version=0)
    assert gate.rejected == {"out_of_range": 1} and gate.admitted == 0


def test_the_audits_fragment_over_the_wire_of_a_serial_cartpole_run_is_counted_and_training_goes_on():
    from distirl.actors.runner import make_backend

    _, cfg = resolve_config("configs/cartpole_ppo.yaml", ["learner.train_batch_size=512", "ppo.epochs=1"])
    backend = make_backend(cfg, num_workers=1, serial=True, address=None)
    try:
        sampler = backend.samplers[0]
        honest = sampler.sample

        def hostile():                  # the worker's first fragment carries rewards of 3e38
            f = honest()
            if f.seq == 0:
                f = dataclasses.replace(f, rewards=np.full_like(f.rewards, 3e38))
            return f

        sampler.sample = hostile
        metrics = backend.train_step()
        assert metrics["rejected_out_of_range"] == 1 and metrics["nonfinite_updates"] == 0
        assert all(np.isfinite(v) for v in metrics.values() if isinstance(v, float))
        assert all(np.isfinite(w).all() for w in backend.learner.weights().values())
    finally:
        backend.close()


@pytest.mark.parametrize("discrete", [True, False], ids=["cartpole", "pendulum"])
def test_values_just_under_the_bound_are_admitted_and_a_ppo_update_stays_finite(discrete):
    gate, learner = AdmissionGate(spec_of(discrete)), on_policy("ppo", discrete)
    f = fragment(discrete, seq=0, scale=BOUND)          # |x| up to 0.999e6, episode return 0.999e9
    assert np.abs(f.rewards).max() > 0.99 * BOUND
    assert gate.admit(f, learner_version=0), gate.rejected
    learner.add(f)
    metrics = learner.update()
    assert metrics["nonfinite_updates"] == 0
    assert all(np.isfinite(v) for v in metrics.values()), metrics
    assert all(np.isfinite(w).all() for w in learner.weights().values())
    assert gate.admit(fragment(discrete, seq=1, scale=1.01 * BOUND), learner_version=1) is False
    assert gate.rejected == {"out_of_range": 1}


def test_gae_of_the_worst_admissible_fragment_stays_within_float32():
    """|delta| <= |r| + |V'| + |V| <= 3 * max_abs, and GAE sums at most T of them (gamma = lambda = 1 is the worst
    case): the longest fragment of configs/ (256 steps) is some 32 orders of magnitude from overflowing."""
    t, b = 256, BOUND
    adv = gae(np.full((t, 1), b), np.full((t, 1), -b), np.full((t, 1), b), np.zeros((t, 1), bool),
              np.zeros((t, 1), bool), gamma=1.0, lam=1.0)
    assert np.isfinite(adv).all() and adv[0, 0] == np.float32(3 * b * t)
    with pytest.raises(ValueError, match="float32"):     # a bound that would let it overflow is refused
        dataclasses.replace(spec_of(True), max_abs=1e34, max_abs_return=1e34)


@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
@pytest.mark.parametrize("poison", ["nan", "3e38"])
@pytest.mark.parametrize("algorithm", ["ppo", "trpo", "reinforce"])
def test_a_poisoned_on_policy_update_is_rolled_back_bitwise_and_counted(algorithm, poison, caplog):
    learner = on_policy(algorithm)
    learner.add(fragment(True, seq=0))
    assert learner.update()["nonfinite_updates"] == 0          # optimiser state is not empty any more
    before = train_state(learner)
    f = fragment(True, seq=1)
    rewards = f.rewards.copy()
    if poison == "nan":                         # past admission: what an overflow inside the learner would give
        rewards[3, 1] = np.nan
    else:                                       # the audit's fragment, as if the gate had let it through
        rewards[:] = 3e38
    learner.add(dataclasses.replace(f, rewards=rewards))
    with caplog.at_level(logging.WARNING, logger="distirl.rl.rollback"):
        metrics = learner.update()
    assert metrics["nonfinite_updates"] == 1 and learner.guard.count == 1
    assert_same_tree(before, train_state(learner))
    assert len([r for r in caplog.records if "rolled back" in r.getMessage()]) == 1
    assert learner.version == 2 and learner.trained_steps == T * M
    learner.add(fragment(True, seq=2, policy_version=learner.version))          # training goes on
    metrics = learner.update()
    assert metrics["nonfinite_updates"] == 1 and learner.trained_steps == 2 * T * M
    assert any(not np.array_equal(v, before["weights"][k]) for k, v in learner.weights().items())
    assert all(np.isfinite(w).all() for w in learner.weights().values())
    assert learner.state_tree()["nonfinite_updates"] == 1


def test_a_nan_loss_is_rolled_back_with_the_observation_statistics(monkeypatch):
    learner = on_policy("ppo")
    learner.add(fragment(True, seq=0))
    learner.update()
    before = train_state(learner)
    real = learner.algorithm.update
    monkeypatch.setattr(learner.algorithm, "update", lambda batch: real(batch) | {"policy_loss": float("nan")})
    learner.add(fragment(True, seq=1, scale=3.0))       # moves the observation statistics
    assert learner.update()["nonfinite_updates"] == 1
    assert_same_tree(before, train_state(learner))


def test_a_poisoned_gail_update_rolls_the_discriminator_and_its_reward_scale_back_too():
    from distirl.irl.adversarial import AdversarialConfig
    from distirl.irl.gail import GAILConfig
    from distirl.jobs.imitation import make_reward_learner

    expert = reward_transitions(fragment(False, seq=9))
    learner = Learner(env=env_of(False), policy=PolicyConfig(hidden=(16, 16)),
                      ppo=PPOConfig(epochs=2, minibatch_size=8), learner=LearnerConfig(train_batch_size=T * M), seed=0,
                      reward_learner=lambda: make_reward_learner(
                          "gail", obs_dim=3, act_dim=1, discrete=False, expert=expert, seed=0,
                          config=GAILConfig(hidden=(8,), normalize_reward=True), schedule=AdversarialConfig()))
    learner.add(fragment(False, seq=0))
    learner.update()
    before = train_state(learner) | {"reward_learner": copy.deepcopy(learner.reward_learner.state())}
    f = fragment(False, seq=1)
    obs = f.obs.copy()
    obs[2, 0, 1] = np.nan
    learner.add(dataclasses.replace(f, obs=obs))
    assert learner.update()["nonfinite_updates"] == 1
    assert_same_tree(before, train_state(learner) | {"reward_learner": learner.reward_learner.state()})


def off_policy(algorithm: str) -> OffPolicyLearner:
    _, cfg = resolve_config(f"configs/{algorithm}_pendulum.yaml", [
        f"{algorithm}.learning_starts=0", f"{algorithm}.updates_per_step=0.25", f"{algorithm}.batch_size=16",
        f"learner.train_batch_size={T * M}", "policy.hidden=[16,16]", "env.num_envs=2", f"rollout.fragment_length={T}"])
    return make_learner(**backend_kwargs(cfg, 1)[0])


@pytest.mark.parametrize("algorithm", ["sac", "td3"])
def test_a_poisoned_off_policy_update_is_rolled_back_bitwise_and_counted(algorithm, monkeypatch):
    learner = off_policy(algorithm)
    learner.add(fragment(False, seq=0))
    assert learner.update()["nonfinite_updates"] == 0 and learner.gradient_steps == T * M // 4
    before, steps = train_state(learner), learner.gradient_steps
    real, calls = learner.algorithm.update, []

    def poisoned(b):        # the third gradient step of this call leaves a NaN weight behind: the next one raises
        calls.append(1)     # (SAC's Normal refuses a NaN mean) or reports NaN losses (TD3)
        out = real(b)
        if len(calls) == 3:
            with torch.no_grad():
                next(learner.policy.parameters()).view(-1)[0] = float("nan")
        return out

    monkeypatch.setattr(learner.algorithm, "update", poisoned)
    learner.add(fragment(False, seq=1))
    metrics = learner.update()
    assert metrics["nonfinite_updates"] == 1 and learner.gradient_steps == steps
    assert len(calls) < T * M // 4              # it stopped at the first bad step
    assert_same_tree(before, train_state(learner))
    monkeypatch.setattr(learner.algorithm, "update", real)
    learner.add(fragment(False, seq=2))
    assert learner.update()["nonfinite_updates"] == 1 and learner.gradient_steps == steps + T * M // 4
    assert all(np.isfinite(w).all() for w in learner.weights().values())


def test_an_exception_with_finite_state_is_not_swallowed(monkeypatch):
    learner = on_policy("ppo")

    def broken(batch):
        raise RuntimeError("a lost group member")

    monkeypatch.setattr(learner.algorithm, "update", broken)
    learner.add(fragment(True, seq=0))
    with pytest.raises(RuntimeError, match="lost group member"):
        learner.update()
    assert learner.guard.count == 0
