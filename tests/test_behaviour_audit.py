"""The behaviour audit at admission: an on-policy fragment is admitted only when its log-probabilities are those of
its own actions under the policy version it claims; forged ones are rejected by reason and never reach an update."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from distirl.envs.make import EnvConfig
from distirl.jobs.training import resolve_config
from distirl.nets.policy import PolicyConfig
from distirl.rl.admission import AdmissionGate, FragmentSpec
from distirl.rl.behaviour import MAX_KEPT_VERSIONS, BehaviourAudit, fragment_log_probs, log_prob_excess
from distirl.rl.learner import Learner, LearnerConfig
from distirl.rl.offpolicy import make_learner
from distirl.rl.ppo import PPOConfig
from distirl.rl.rollout import RolloutConfig, Sampler

T, M = 16, 2
POLICY = PolicyConfig(hidden=(16, 16))
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def env_of(discrete: bool) -> EnvConfig:
    return EnvConfig(id="CartPole-v1" if discrete else "Pendulum-v1", num_envs=M)


def setup(discrete: bool, lag: int = 1) -> tuple[Learner, Sampler, AdmissionGate]:
    """A PPO learner, a sampler holding its version-0 weights and a gate with the learner's check."""
    env = env_of(discrete)
    learner = Learner(env=env, policy=POLICY, ppo=PPOConfig(epochs=4, minibatch_size=8, lr=3e-3),
                      learner=LearnerConfig(train_batch_size=T * M, max_policy_lag=lag), seed=0)
    sampler = Sampler(env=env, policy=POLICY, rollout=RolloutConfig(fragment_length=T), actor_id=0, seed=1)
    sampler.set_weights(learner.version, learner.weights())
    spec = FragmentSpec(obs_shape=(4,) if discrete else (3,), action_shape=() if discrete else (1,),
                        num_actions=2 if discrete else 0, num_envs=M, fragment_length=T, num_actors=1)
    return learner, sampler, AdmissionGate(spec, learner.check_behaviour)


def update_once(learner: Learner, sampler: Sampler) -> None:
    """One update on an honest fragment of the learner's version (not through the gate)."""
    assert learner.add(sampler.sample())
    learner.update()


def test_log_prob_excess_matches_a_plain_loop():
    rng = np.random.default_rng(0)
    claimed, recomputed = rng.normal(0, 20, (7, 3)), rng.normal(0, 20, (7, 3))
    claimed[0, 0] = recomputed[0, 0] + 1e-3 * (1 + abs(recomputed[0, 0])) * 0.5    # inside
    claimed[1, 1] = recomputed[1, 1] - 1e-3 * (1 + abs(recomputed[1, 1])) * 2.0    # outside
    got = log_prob_excess(claimed, recomputed, 1e-3)
    for t in range(7):
        for m in range(3):
            want = abs(claimed[t, m] - recomputed[t, m]) - 1e-3 * (1 + abs(recomputed[t, m]))
            assert got[t, m] == pytest.approx(want, abs=1e-12)
    assert got[0, 0] < 0 < got[1, 1]


@pytest.mark.parametrize("discrete", [True, False], ids=["cartpole", "pendulum"])
def test_honest_fragments_are_admitted_at_the_learners_version_and_one_behind(discrete):
    learner, sampler, gate = setup(discrete)
    old = Sampler(env=env_of(discrete), policy=POLICY, rollout=RolloutConfig(fragment_length=T), actor_id=0, seed=2)
    old.set_weights(0, learner.weights())
    assert gate.admit(sampler.sample(), learner.version), gate.rejected
    update_once(learner, sampler)
    assert learner.version == 1
    stale = dataclasses.replace(old.sample(), seq=5)      # sampled at version 0, the lag allows one version
    live = fragment_log_probs(learner.policy, stale)
    assert log_prob_excess(stale.log_probs, live, 1e-3).max() > 0, "the update must move log pi for this test"
    assert gate.admit(stale, learner.version), gate.rejected
    sampler.set_weights(learner.version, learner.weights())
    assert gate.admit(dataclasses.replace(sampler.sample(), seq=6), learner.version), gate.rejected
    assert gate.admitted == 3 and not gate.rejected


@pytest.mark.parametrize("discrete", [True, False], ids=["cartpole", "pendulum"])
def test_forged_log_probs_and_forged_actions_are_rejected_and_counted(discrete):
    learner, sampler, gate = setup(discrete)
    f = sampler.sample()
    lp = f.log_probs.astype(np.float64)
    slack = 1e-3 * (1 + np.abs(lp))
    inside = f.log_probs.copy()
    inside[3, 1] = lp[3, 1] + 0.5 * slack[3, 1]
    outside = f.log_probs.copy()
    outside[3, 1] = lp[3, 1] + 2.0 * slack[3, 1]
    swapped = 1 - f.actions if discrete else f.actions + np.float32(0.5)
    forged = {"one step outside the tolerance": dict(log_probs=outside),
              "the -1e3 that forced rollbacks": dict(log_probs=np.full_like(f.log_probs, -1e3)),
              "other actions, the same log-probs": dict(actions=swapped)}
    for seq, changes in enumerate(forged.values(), start=1):
        assert not gate.admit(dataclasses.replace(f, seq=seq, **changes), learner.version), changes
    assert gate.rejected == {"log_prob_mismatch": len(forged)} and gate.admitted == 0
    with pytest.raises(Exception, match=r"field 'log_probs' at step 3, env 1"):
        learner.check_behaviour(dataclasses.replace(f, log_probs=outside))
    assert gate.admit(dataclasses.replace(f, seq=9, log_probs=inside), learner.version)


def test_a_fragment_must_claim_the_version_that_sampled_it():
    learner, sampler, gate = setup(False)
    v0 = sampler.sample()
    update_once(learner, sampler)
    sampler.set_weights(1, learner.weights())
    v1 = sampler.sample()
    assert not gate.admit(dataclasses.replace(v0, policy_version=1, seq=10), learner.version)
    assert not gate.admit(dataclasses.replace(v1, policy_version=0, seq=11), learner.version)
    assert gate.rejected == {"log_prob_mismatch": 2}
    assert gate.admit(dataclasses.replace(v1, seq=12), learner.version)


def test_after_a_checkpoint_load_only_the_loaded_version_is_vouched_for():
    learner, sampler, gate = setup(True)
    v0 = sampler.sample()
    update_once(learner, sampler)
    learner.load_state(learner.state())
    assert sorted(learner.behaviour.versions) == [1]
    assert not gate.admit(dataclasses.replace(v0, seq=20), learner.version)
    assert gate.rejected == {"version_unknown": 1}
    sampler.set_weights(1, learner.weights())
    assert gate.admit(dataclasses.replace(sampler.sample(), seq=21), learner.version)


def test_kept_versions_follow_the_policy_lag_and_older_ones_are_left_to_the_staleness_rule():
    learner, sampler, gate = setup(True, lag=2)
    v0 = sampler.sample()
    for _ in range(3):
        update_once(learner, sampler)
    assert sorted(learner.behaviour.versions) == [1, 2, 3]
    forged = dataclasses.replace(v0, log_probs=np.full_like(v0.log_probs, -1e3), seq=30)
    assert gate.admit(forged, learner.version)          # three versions behind: not audited ...
    assert not learner.add(forged) and learner.dropped_stale == 1     # ... and never trained on


def test_an_off_policy_learner_takes_no_log_probabilities_and_checks_none():
    env = env_of(False)
    learner = make_learner(env=env, policy=POLICY, learner=LearnerConfig(algorithm="sac", train_batch_size=T * M),
                           seed=0)
    sampler = Sampler(env=env, policy=POLICY, rollout=RolloutConfig(fragment_length=T), actor_id=0, seed=1,
                      kind="squashed")
    f = sampler.sample()
    learner.check_behaviour(dataclasses.replace(f, log_probs=np.full_like(f.log_probs, -1e3)))


def test_the_tolerance_is_checked():
    with pytest.raises(ValueError, match="learner.log_prob_tolerance"):
        LearnerConfig(log_prob_tolerance=0.0)
    with pytest.raises(ValueError, match="learner.log_prob_tolerance"):
        LearnerConfig(log_prob_tolerance=float("nan"))


def test_a_worker_forging_log_probs_in_a_serial_run_is_counted_and_training_goes_on():
    from distirl.actors.runner import make_backend

    _, cfg = resolve_config("configs/cartpole_ppo.yaml", ["learner.train_batch_size=512", "ppo.epochs=1"])
    backend = make_backend(cfg, num_workers=1, serial=True, address=None)
    try:
        sampler = backend.samplers[0]
        honest = sampler.sample
        sent = []

        def hostile():                  # the worker's first fragment claims log-probabilities of -1e3
            f = honest()
            if not sent:
                sent.append(f.seq)
                f = dataclasses.replace(f, log_probs=np.full_like(f.log_probs, -1e3))
            return f

        sampler.sample = hostile
        metrics = backend.train_step()
        assert metrics["rejected_log_prob_mismatch"] == 1 and metrics["nonfinite_updates"] == 0
        assert all(np.isfinite(w).all() for w in backend.learner.weights().values())
    finally:
        backend.close()


def test_memory_stays_bounded_under_any_lag_and_what_is_not_kept_is_rejected():
    learner, sampler, _ = setup(True)
    audit = BehaviourAudit(learner.policy, 0, max_lag=10 ** 9, tolerance=1e-3)
    v0 = sampler.sample()
    for v in range(1, MAX_KEPT_VERSIONS + 3):
        audit.record(v)
    assert len(audit.versions) == MAX_KEPT_VERSIONS + 1 and min(audit.versions) == 2
    with pytest.raises(Exception, match="version_unknown|policy version 0 is not one"):
        audit.check(v0)             # within the lag, so not left to the staleness rule
