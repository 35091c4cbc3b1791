"""The learner's admission gate: every poisoned but well-formed fragment is rejected and counted by reason."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from distirl.rl.admission import SEQ_STRIDE, AdmissionGate, FragmentSpec, RejectedFragment, check_fragment
from distirl.types import Fragment

SPEC = FragmentSpec(obs_shape=(5,), action_shape=(2,), num_actions=0, num_envs=3, fragment_length=4, num_actors=2)
DISCRETE = dataclasses.replace(SPEC, action_shape=(), num_actions=2)


def fragment(discrete: bool = False, **changes) -> Fragment:
    rng = np.random.default_rng(0)
    t, m = 4, 3
    f = dict(obs=rng.normal(size=(t, m, 5)).astype(np.float32), next_obs=rng.normal(size=(t, m, 5)).astype(np.float32),
             actions=(rng.integers(0, 2, (t, m)).astype(np.int64) if discrete
                      else rng.normal(size=(t, m, 2)).astype(np.float32)),
             rewards=rng.normal(size=(t, m)).astype(np.float32), terminated=np.zeros((t, m), bool),
             truncated=np.zeros((t, m), bool), log_probs=rng.normal(size=(t, m)).astype(np.float32),
             values=rng.normal(size=(t, m)).astype(np.float32), episode_returns=np.array([3.0], np.float32),
             episode_lengths=np.array([7], np.int64), policy_version=1, actor_id=1, seq=5)
    f.update(changes)
    return Fragment(**f)


def _poison(name, value_fn):
    def make():
        f = fragment()
        arr = getattr(f, name).copy()
        arr.reshape(-1)[0] = value_fn()
        return dataclasses.replace(f, **{name: arr})
    return make


POISONED = [
    ("nan reward", _poison("rewards", lambda: np.nan), "not_finite"),
    ("inf reward", _poison("rewards", lambda: np.inf), "not_finite"),
    ("nan observation", _poison("obs", lambda: np.nan), "not_finite"),
    ("inf next observation", _poison("next_obs", lambda: -np.inf), "not_finite"),
    ("nan action", _poison("actions", lambda: np.nan), "not_finite"),
    ("nan log-prob", _poison("log_probs", lambda: np.nan), "not_finite"),
    ("nan value", _poison("values", lambda: np.nan), "not_finite"),
    ("nan episode return", _poison("episode_returns", lambda: np.nan), "not_finite"),
    ("reward 3e38", _poison("rewards", lambda: 3e38), "out_of_range"),
    ("observation -2e6", _poison("obs", lambda: -2e6), "out_of_range"),
    ("next observation 2e6", _poison("next_obs", lambda: 2e6), "out_of_range"),
    ("action 1e7", _poison("actions", lambda: 1e7), "out_of_range"),
    ("log-prob -1e30", _poison("log_probs", lambda: -1e30), "out_of_range"),
    ("value 1e20", _poison("values", lambda: 1e20), "out_of_range"),
    ("episode return 2e9", _poison("episode_returns", lambda: 2e9), "out_of_range"),
    ("observation width 7", lambda: fragment(obs=np.zeros((4, 3, 7), np.float32),
                                             next_obs=np.zeros((4, 3, 7), np.float32)), "bad_shape"),
    ("fragment too long", lambda: fragment(**{k: np.zeros((5, 3) + s, d) for k, s, d in [
        ("obs", (5,), np.float32), ("next_obs", (5,), np.float32), ("actions", (2,), np.float32),
        ("rewards", (), np.float32), ("terminated", (), bool), ("truncated", (), bool),
        ("log_probs", (), np.float32), ("values", (), np.float32)]}), "bad_shape"),
    ("action width 3", lambda: fragment(actions=np.zeros((4, 3, 3), np.float32)), "bad_action"),
    ("discrete actions on a box space", lambda: fragment(discrete=True), "bad_action"),
    ("policy version 2^40", lambda: fragment(policy_version=2 ** 40), "future_version"),
    ("actor id 999", lambda: fragment(actor_id=999), "unknown_actor"),
    ("zero-length episode", lambda: fragment(episode_lengths=np.array([0], np.int64)), "bad_episodes"),
]


@pytest.mark.parametrize("label, make, reason", POISONED, ids=[p[0] for p in POISONED])
def test_poisoned_fragments_are_rejected_by_reason(label, make, reason):
    gate = AdmissionGate(SPEC)
    assert not gate.admit(make(), learner_version=3)
    assert gate.rejected == {reason: 1} and gate.admitted == 0 and gate.last_seq == {}
    assert gate.admit(fragment(), learner_version=3)          # the honest fragment still gets in


def test_discrete_actions_out_of_range_are_rejected():
    f = fragment(discrete=True)
    check_fragment(f, DISCRETE, 3, None)
    acts = f.actions.copy()
    acts[0, 0] = 2
    with pytest.raises(RejectedFragment, match="bad_action"):
        check_fragment(dataclasses.replace(f, actions=acts), DISCRETE, 3, None)


def test_replays_and_duplicates_are_dropped_and_restarts_start_above():
    gate = AdmissionGate(SPEC)
    assert gate.admit(fragment(seq=5), 3)
    assert not gate.admit(fragment(seq=5), 3)            # duplicate
    assert not gate.admit(fragment(seq=4), 3)            # replay of an older one
    assert gate.admit(fragment(seq=6), 3)
    assert gate.admit(fragment(seq=SEQ_STRIDE), 3)        # a restarted worker's first fragment
    assert not gate.admit(fragment(seq=7), 3)             # its dead incarnation's late fragment
    assert gate.rejected == {"replayed_seq": 3} and gate.last_seq == {1: SEQ_STRIDE}
    assert gate.admit(fragment(seq=0, actor_id=0), 3)     # sequence numbers are per actor


def test_current_and_older_versions_are_admitted_future_ones_not():
    gate = AdmissionGate(SPEC)
    assert gate.admit(fragment(policy_version=3, seq=1), 3) and gate.admit(fragment(policy_version=0, seq=2), 3)
    assert not gate.admit(fragment(policy_version=4, seq=3), 3)


def test_silent_actors_are_named():
    gate = AdmissionGate(SPEC)
    assert gate.silent_actors(60.0) == [0, 1]
    gate.admit(fragment(), 3)
    assert gate.silent_actors(60.0) == [0] and gate.silent_actors(-1.0) == [0, 1]


def test_expected_bytes_bounds_a_real_fragment():
    f = fragment()
    real = sum(a.nbytes for a in f.arrays().values())
    assert real <= SPEC.expected_bytes() <= 3 * real


def test_a_sender_cannot_speak_for_another_actor():
    gate = AdmissionGate(SPEC)
    assert not gate.admit(fragment(actor_id=1), 3, sender=0)
    assert gate.rejected == {"impersonation": 1}
    assert gate.admit(fragment(actor_id=1), 3, sender=1) and gate.admit(fragment(actor_id=0, seq=9), 3)


def test_magnitudes_up_to_the_bounds_are_admitted():
    f = fragment()
    for name in ("obs", "next_obs", "actions", "rewards", "log_probs", "values"):
        arr = getattr(f, name).copy()
        arr.reshape(-1)[:2] = SPEC.max_abs, -SPEC.max_abs
        f = dataclasses.replace(f, **{name: arr})
    f = dataclasses.replace(f, episode_returns=np.array([SPEC.max_abs_return, -SPEC.max_abs_return], np.float32),
                            episode_lengths=np.array([3, 4], np.int64))
    check_fragment(f, SPEC, 3, None)
    with pytest.raises(ValueError, match="max_abs"):
        dataclasses.replace(SPEC, max_abs=2e9)                  # above max_abs_return
