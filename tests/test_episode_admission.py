"""The model-based RL episode path's admission gate: every rejection reason of ``check_episode``, the gate's state
(sequence numbers, owed seeds), the derived message limit, and a hostile key holder over real Curve sockets on
loopback (no Ray): forged, poisoned and replayed episodes are counted by reason and every honest one arrives."""
from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from distirl.actors.mbrl_collector import EpisodeInbox, episode_message
from distirl.planning.admission import EpisodeGate, EpisodeSpec, ReceivedEpisode, RejectedEpisode, check_episode
from distirl.planning.loop import Episode
from distirl.transport.channel import TrajectorySender, TransportConfig
from distirl.transport.wire import MAX_HEADER_BYTES

# Pendulum-v1 with max_episode_steps=16, action_repeat 2 (8 decisions), planner bounds +-2, budget 40, 2 workers
SPEC = EpisodeSpec(obs_dim=3, act_dim=1, max_env_steps=16, action_repeat=2, num_workers=2, lower=(-2.0,),
                   upper=(2.0,), budget=40)


def _episode(t: int = 5, seed: int = 7, **kw) -> Episode:
    rng = np.random.default_rng(t)
    fields = dict(obs=rng.uniform(-1, 1, size=(t + 1, 3)).astype(np.float32),
                  actions=rng.uniform(-2, 2, size=(t, 1)).astype(np.float32),
                  ret=-12.5, env_steps=2 * t, terminated=False, seed=seed, plan_ms=3.5, plans=t, evaluations=40 * t)
    fields.update(kw)
    return Episode(**fields)


def _received(actor_id: int = 1, seq: int = 3, version: int = 2, **kw) -> ReceivedEpisode:
    return ReceivedEpisode(actor_id=actor_id, seq=seq, policy_version=version, episode=_episode(**kw))


def _check(r: ReceivedEpisode, *, version: int = 2, last_seq: int | None = 2, sender: int | None = 1,
           owed: frozenset[int] = frozenset({7, 9})) -> None:
    check_episode(r, SPEC, version, last_seq, sender, owed)


def test_an_honest_episode_is_admitted():
    _check(_received())                                                    # raises nothing
    _check(_received(seq=0), last_seq=None, sender=None)                   # first one, unauthenticated transport
    _check(_received(t=8, env_steps=16, plans=9, evaluations=9 * 40))      # the longest; a last, unrecorded plan
    _check(_received(t=7, env_steps=15, terminated=False))                 # a decision cut short by the time limit
    _check(_received(t=5, env_steps=9, terminated=True))                   # terminated in a decision's first step
    _check(_received(t=0, env_steps=1, plans=1, evaluations=40, terminated=True,
                     obs=np.zeros((1, 3), np.float32), actions=np.zeros((0, 1), np.float32)))
    _check(_received(version=0, plans=0, evaluations=0, plan_ms=0.0), version=0)   # random actions


def _wide(r: ReceivedEpisode, obs_dim: int = 999, act_dim: int = 1) -> ReceivedEpisode:
    t = r.episode.actions.shape[0]
    ep = dataclasses.replace(r.episode, obs=np.zeros((t + 1, obs_dim), np.float32),
                             actions=np.zeros((t, act_dim), np.float32))
    return dataclasses.replace(r, episode=ep)


def _set(**fields):
    return lambda r: dataclasses.replace(r, episode=dataclasses.replace(r.episode, **fields))


def _nan_at(name: str, value: float):
    def mutate(r: ReceivedEpisode) -> ReceivedEpisode:
        arr = getattr(r.episode, name).copy()
        arr[1, 0] = value
        return dataclasses.replace(r, episode=dataclasses.replace(r.episode, **{name: arr}))
    return mutate


@pytest.mark.parametrize("mutate,kw,reason,match", [
    (lambda r: dataclasses.replace(r, actor_id=2), {}, "unknown_actor", "actor id 2, known 0..1"),
    (lambda r: r, {"sender": 0}, "impersonation", "sender 0 sent an episode of worker 1"),
    (lambda r: dataclasses.replace(r, policy_version=2 ** 60), {}, "future_version", "ahead of the driver's 2"),
    (lambda r: dataclasses.replace(r, seq=2), {}, "replayed_seq", "seq 2 after 2"),
    (lambda r: dataclasses.replace(r, seq=1), {}, "replayed_seq", "seq 1 after 2"),
    (_wide, {}, "bad_shape", "observations 999 and actions 1 wide"),
    (lambda r: _wide(r, obs_dim=3, act_dim=2), {}, "bad_shape", "observations 3 and actions 2 wide"),
    (lambda r: _received(t=9, env_steps=16), {}, "too_long", "9 decisions, at most 8"),
    (_nan_at("obs", np.nan), {}, "not_finite", "array 'obs'"),
    (_nan_at("obs", np.inf), {}, "not_finite", "array 'obs'"),
    (_nan_at("actions", np.inf), {}, "not_finite", "array 'actions'"),
    (_set(ret=float("nan")), {}, "not_finite", "meta field 'ret'"),
    (_set(ret=-1e300), {}, "not_finite", "meta field 'ret'"),              # beyond float32
    (_set(plan_ms=float("inf")), {}, "not_finite", "meta field 'plan_ms'"),
    (_set(plan_ms=float("nan")), {}, "not_finite", "meta field 'plan_ms'"),  # NaN passes Episode's 'plan_ms < 0'
    (_nan_at("actions", 2.5), {}, "bad_action", "outside the bounds"),
    (_nan_at("actions", -2.001), {}, "bad_action", "outside the bounds"),
    (_set(env_steps=12), {}, "bad_counts", "12 env steps for 5 decisions of 2 \\(admissible 9..11\\)"),
    (_set(env_steps=8), {}, "bad_counts", "8 env steps for 5 decisions"),
    (lambda r: _received(t=8, env_steps=17, plans=8, evaluations=320), {}, "bad_counts", "admissible 15..16"),
    (_set(env_steps=2 ** 60), {}, "bad_counts", "env steps"),
    (_set(plans=7), {}, "bad_counts", "7 plans"),
    (_set(evaluations=40 * 5 + 1), {}, "bad_counts", "201 evaluations"),
    (_set(seed=8), {}, "unassigned_seed", "seed 8 is not one assigned to worker 1"),
    (_set(seed=9), {"owed": frozenset({7})}, "unassigned_seed", "seed 9"),        # already received
])
def test_each_rejection_names_its_reason(mutate, kw, reason, match):
    r = mutate(_received())
    with pytest.raises(RejectedEpisode, match=match) as info:
        _check(r, **kw)
    assert info.value.reason == reason


def test_the_gate_counts_rejections_keeps_sequence_and_consumes_seeds():
    gate = EpisodeGate(SPEC)
    gate.assign(0, [7, 9])
    gate.assign(1, [8])
    forged = ReceivedEpisode(actor_id=0, seq=10 ** 6, policy_version=0, episode=_episode(seed=8))  # worker 1's
    assert not gate.admit(forged, 0, sender=0)
    assert not gate.admit(dataclasses.replace(forged, actor_id=1), 0, sender=0)
    # neither touched worker 0's sequence nor worker 1's seed: the honest episodes still get in
    assert gate.admit(ReceivedEpisode(0, 0, 0, _episode(seed=7)), 0, sender=0)
    assert gate.admit(ReceivedEpisode(1, 0, 0, _episode(seed=8)), 0, sender=1)
    assert not gate.admit(ReceivedEpisode(0, 1, 0, _episode(seed=7)), 0, sender=0)     # seed 7 already in
    assert not gate.admit(ReceivedEpisode(0, 0, 0, _episode(seed=9)), 0, sender=0)     # seq 0 again
    assert gate.admit(ReceivedEpisode(0, 5, 0, _episode(seed=9)), 0, sender=0)
    assert gate.rejected == {"unassigned_seed": 2, "impersonation": 1, "replayed_seq": 1}
    assert gate.admitted == 3 and gate.owed == {0: set(), 1: set()} and gate.last_seq == {0: 5, 1: 0}


def test_the_message_limit_comes_from_the_largest_episode():
    assert SPEC.max_decisions == 8 and EpisodeSpec(**{**vars(SPEC), "max_env_steps": 15}).max_decisions == 8
    assert SPEC.expected_bytes() == 4 * (9 * 3 + 8 * 1)
    inbox = EpisodeInbox(SPEC)
    try:
        assert inbox.max_bytes == 4 * SPEC.expected_bytes() + MAX_HEADER_BYTES
    finally:
        inbox.close()
    fixed = EpisodeInbox(SPEC, TransportConfig(max_message_bytes=12345))
    fixed.close()
    assert fixed.max_bytes == 12345
    with pytest.raises(ValueError, match="time limit"):
        import gymnasium as gym

        import distirl.envs  # noqa: F401
        EpisodeSpec.from_env(gym.make("distirl/Easy21-v0"), action_repeat=1, num_workers=1, lower=[0.0],
                             upper=[1.0], budget=1)


def _honest(seed: int) -> Episode:
    return _episode(seed=seed, ret=-float(seed))


def test_hostile_key_holder_over_curve_sockets_every_honest_episode_arrives():
    inbox = EpisodeInbox(SPEC)
    inbox.gate.assign(0, [1, 3])
    inbox.gate.assign(1, [2])
    honest = [TrajectorySender(inbox.receiver.endpoint_for(i)) for i in range(2)]
    forger = TrajectorySender(inbox.receiver.endpoint_for(0))          # holds worker 0's keys
    bad = {
        "impersonation": [episode_message(_episode(seed=2), worker_id=1, seq=100, version=0)],
        "unassigned_seed": [episode_message(_episode(seed=2), worker_id=0, seq=100, version=0),   # worker 1's seed
                            episode_message(_episode(seed=99), worker_id=0, seq=101, version=0)],
        "not_finite": [episode_message(_episode(seed=1, obs=np.full((6, 3), np.nan, np.float32)), worker_id=0,
                                       seq=102, version=0),
                       episode_message(_episode(seed=1, actions=np.full((5, 1), np.inf, np.float32)), worker_id=0,
                                       seq=103, version=0),
                       episode_message(_episode(seed=1, ret=float("nan")), worker_id=0, seq=104, version=0)],
        "bad_shape": [episode_message(_episode(seed=1, obs=np.zeros((6, 999), np.float32)), worker_id=0,
                                      seq=105, version=0)],
        "future_version": [episode_message(_episode(seed=1), worker_id=0, seq=106, version=2 ** 60)],
        "too_long": [episode_message(_episode(t=9, seed=1, env_steps=16), worker_id=0, seq=107, version=0)],
        "unknown_actor": [episode_message(_episode(seed=1), worker_id=5, seq=108, version=0)],
    }
    # above the derived limit in all (each frame below it): 256 MB would have let it through to admission
    big = episode_message(_episode(seed=1, obs=np.zeros((6, 2000), np.float32),
                                   actions=np.zeros((5, 1000), np.float32)), worker_id=0, seq=109, version=0)
    try:
        for messages in bad.values():
            for m in messages:
                forger.send_message(m)
        forger.send_message(big)
        honest[0].send_message(episode_message(_honest(1), worker_id=0, seq=0, version=0))
        honest[1].send_message(episode_message(_honest(2), worker_id=1, seq=0, version=0))
        honest[1].send_message(episode_message(_honest(2), worker_id=1, seq=0, version=0))   # replayed
        honest[0].send_message(episode_message(_honest(3), worker_id=0, seq=1, version=0))
        honest[0].send_message(episode_message(_honest(3), worker_id=0, seq=2, version=0))   # seed again
        want = {k: len(v) for k, v in bad.items()}
        want["replayed_seq"] = 1
        want["unassigned_seed"] += 1
        got: dict[int, Episode] = {}
        deadline = time.monotonic() + 20
        while (len(got) < 3 or sum(inbox.rejected.values()) < sum(want.values()) + 1) and time.monotonic() < deadline:
            ep = inbox.take(100, driver_version=0)          # never raises, whatever arrives
            if ep is not None:
                got[ep.seed] = ep
        assert sorted(got) == [1, 2, 3]
        assert all(got[s].ret == -s for s in got)          # the honest ones (forged ones return -12.5)
        assert inbox.rejected == {**want, "too_large": 1}
        counters = inbox.counters()
        assert counters["dropped_messages"] == sum(want.values()) + 1 and counters["admitted_episodes"] == 3
        assert counters["rejected_impersonation"] == 1 and counters["rejected_too_large"] == 1
        assert inbox.gate.owed == {0: set(), 1: set()}
    finally:
        for s in (*honest, forger):
            s.close()
        inbox.close()
