"""The trajectory queue faces hostile senders: peers without the run's keys are refused, authenticated peers'
poisoned fragments are rejected by reason, training goes on, and a stall becomes an error instead of a hang."""
from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import pytest
import zmq

from distirl.actors.runner import make_backend
from distirl.jobs.training import resolve_config
from distirl.transport.channel import TrajectorySender, TransportConfig, fragment_message
from distirl.transport.wire import encode

BASE = ["learner.train_batch_size=1024", "workers.step_timeout_s=2"]


def poisoned(fragment, i: int):
    """The i-th of six kinds of poisoned but well-formed fragments."""
    kind = i % 6
    if kind == 0:
        return dataclasses.replace(fragment, rewards=np.full_like(fragment.rewards, np.nan), seq=10 ** 6 + i)
    if kind == 1:
        t, m, _ = fragment.obs.shape
        wide = np.zeros((t, m, 7), np.float32)
        return dataclasses.replace(fragment, obs=wide, next_obs=wide, seq=10 ** 6 + i)
    if kind == 2:
        return dataclasses.replace(fragment, policy_version=2 ** 40, seq=10 ** 6 + i)
    if kind == 3:
        return dataclasses.replace(fragment, actor_id=999, seq=10 ** 6 + i)
    if kind == 4:               # log-probabilities that would overflow PPO's ratio and roll the update back
        return dataclasses.replace(fragment, log_probs=np.full_like(fragment.log_probs, -1e3), seq=10 ** 6 + i)
    return dataclasses.replace(fragment, seq=0)                 # a replay of an early sequence number


@pytest.mark.ray
def test_poison_and_strangers_are_kept_out_while_training_goes_on(ray_session):
    from distirl.actors.runner import backend_kwargs
    from distirl.rl.rollout import Sampler

    # a lag wide enough that the template's version 0 is always audited, never dropped as stale instead
    _, cfg = resolve_config("configs/cartpole_ppo.yaml", BASE + ["learner.max_policy_lag=100"])
    backend = make_backend(cfg, num_workers=2, serial=False, address=None)
    _, sampler_kwargs = backend_kwargs(cfg, 2)
    sampler = Sampler(**sampler_kwargs[0])
    template = sampler.sample()
    sampler.close()
    insider = TrajectorySender(backend.endpoint)             # holds the keys: its fragments reach admission
    stranger = TrajectorySender(backend.endpoint.address,     # no keys: refused at the handshake
                                TransportConfig(send_timeout_ms=500))
    try:
        for _ in range(2):
            backend.train_step()
            backend.broadcast()
        for _ in range(3):   # queued on its side, never delivered; between refused handshakes it has no pipe
            try:
                stranger.send_frames(encode(fragment_message(template)))
            except zmq.Again:
                pass
        sent = 240
        pusher = threading.Thread(target=lambda: [insider.send(poisoned(template, i)) for i in range(sent)])
        pusher.start()
        metrics = []
        t_end = time.monotonic() + 120
        while (pusher.is_alive() or len(metrics) < 3 or metrics[-1]["dropped_messages"] < sent) \
                and time.monotonic() < t_end:
            metrics.append(backend.train_step())            # the learner drains the queue as it trains
            backend.broadcast()
        pusher.join(timeout=10)
        last = metrics[-1]
        assert not pusher.is_alive() and last["policy_version"] == 2 + len(metrics)     # training went on
        assert all(m["mean_policy_lag"] >= 0 for m in metrics)  # nothing from the future trained the policy
        kinds = ("rejected_not_finite", "rejected_bad_shape", "rejected_future_version", "rejected_unknown_actor",
                 "rejected_log_prob_mismatch", "rejected_replayed_seq")
        assert {k: last.get(k, 0) for k in kinds} == {k: sent // 6 for k in kinds}
        assert last["dropped_messages"] == sent and last["refused_handshakes"] >= 1
        assert np.isfinite(backend.evaluate(2))
    finally:
        stranger._sock.close(linger=0)
        insider.close()
        backend.close()


def test_a_serial_run_that_admits_nothing_stops_with_an_error(monkeypatch):
    from distirl.rl import rollout

    real = rollout.Sampler.sample

    def nan_rewards(self):
        f = real(self)
        return dataclasses.replace(f, rewards=np.full_like(f.rewards, np.nan))

    monkeypatch.setattr(rollout.Sampler, "sample", nan_rewards)
    _, cfg = resolve_config("configs/cartpole_ppo.yaml",
                            BASE + ["workers.stall_timeout_s=3", "workers.step_timeout_s=1"])
    backend = make_backend(cfg, num_workers=1, serial=True, address=None)
    try:
        t0 = time.monotonic()
        with pytest.raises(RuntimeError, match="no fragment admitted for 3 s.*not_finite"):
            backend.train_step()
        assert time.monotonic() - t0 < 30
    finally:
        backend.close()
