"""Ray actor around :class:`~distirl.rl.rollout.Sampler`: samples forever, PUSHes fragments."""
from __future__ import annotations

import os
import threading
import time
import warnings
from typing import Any

import numpy as np
import ray

from distirl.envs.make import EnvConfig
from distirl.nets.policy import PolicyConfig
from distirl.nets.squashed import PolicyKind
from distirl.rl.rollout import RolloutConfig, Sampler
from distirl.transport.auth import Endpoint
from distirl.transport.channel import TrajectorySender, TransportConfig


@ray.remote(max_concurrency=2)
class RolloutWorker:
    """One rollout worker: a vector env, a CPU policy copy and a PUSH socket to the learner.

    ``run`` loops on one thread; ``set_weights`` and ``stop`` arrive on the other and take effect
    between fragments.
    """

    def __init__(self, *, env: EnvConfig, policy: PolicyConfig, rollout: RolloutConfig,
                 transport: TransportConfig, actor_id: int, seed: int, endpoint: str,
                 fail_at_step: int = -1, fragments_per_version: int = 0, lookahead: int = 1,
                 kind: PolicyKind = "gaussian", random_steps: int = 0) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            restarted = ray.get_runtime_context().was_current_actor_reconstructed
        # A restarted worker gets fresh seeds and no injected fault, so it does not replay its death.
        seed = seed + (7919 if restarted else 0)
        self.sampler = Sampler(env=env, policy=policy, rollout=rollout, actor_id=actor_id, seed=seed,
                               fail_at_step=-1 if restarted else fail_at_step, kind=kind,
                               random_steps=0 if restarted else random_steps)
        self.transport = transport
        self.sender = TrajectorySender(endpoint, transport)
        self.restarted = restarted
        self._pending: tuple[int, Any] | None = None
        self._pending_endpoint: Endpoint | None = None
        self._sent = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._new_weights = threading.Event()
        self.fragments_per_version = fragments_per_version
        self.lookahead = lookahead
        self._first_version: int | None = None
        self._grants = 0
        self.send_s = 0.0
        self.sample_s = 0.0
        self.dropped = 0

    def set_weights(self, payload: tuple[int, dict[str, np.ndarray]]) -> None:
        """Stage ``(version, weights)``; the sampling loop adopts them before its next fragment."""
        with self._lock:
            self._pending = payload
        self._new_weights.set()

    def run(self, max_fragments: int = -1, seq_base: int = 0) -> dict[str, Any]:
        """Sample and send until ``stop`` (or ``max_fragments``); returns timing counters. Sequence numbers
        continue from ``seq_base`` (a restarted incarnation's start, above its predecessors')."""
        self.sampler.seq = max(self.sampler.seq, seq_base)
        sent = 0
        while not self._stop.is_set() and (max_fragments < 0 or sent < max_fragments):
            with self._lock:
                pending, self._pending = self._pending, None
                endpoint, self._pending_endpoint = self._pending_endpoint, None
            if endpoint is not None:
                self.sender.close()
                self.sender = TrajectorySender(endpoint, self.transport)
            if pending is not None:
                self.sampler.set_weights(*pending)
                if self._first_version is None:
                    self._first_version = pending[0]
            if not self._may_send(self._sent):
                self._new_weights.wait(0.5)
                self._new_weights.clear()
                continue
            t0 = time.perf_counter()
            fragment = self.sampler.sample()
            t1 = time.perf_counter()
            delivered = self.sender.send(fragment, interrupted=self._must_leave) > 0
            self.send_s += time.perf_counter() - t1
            self.sample_s += t1 - t0
            if not delivered:       # waited on a learner that is gone or a stop: the fragment goes nowhere
                self.dropped += 1
                continue
            sent += 1
            self._sent += 1
        return self.stats()

    def _must_leave(self) -> bool:
        """A blocked send gives up: a new learner endpoint is waiting, or the loop was asked to stop."""
        return self._pending_endpoint is not None or self._stop.is_set()

    def _may_send(self, sent: int) -> bool:
        """Credit rule: at most ``fragments_per_version`` per version, ``lookahead`` versions ahead.

        This keeps an on-policy learner fed without letting fast workers sample data it would
        drop as stale; 0 disables the rule.
        """
        if self.fragments_per_version <= 0:
            return True
        if self._first_version is None:
            return False
        versions = self.sampler.policy_version - self._first_version + 1 + self.lookahead + self._grants
        return sent < self.fragments_per_version * versions

    def connect(self, endpoint: Endpoint, version: int | None = None) -> None:
        """Send to ``endpoint`` (a restarted learner's) from the next fragment on, giving up a send blocked on the
        old one; with ``version`` (the restored learner's) the credit rule starts again there."""
        with self._lock:
            self._pending_endpoint = endpoint
            if version is not None:
                self._first_version, self._sent, self._grants = version, 0, 0
        self._new_weights.set()

    def grant(self) -> None:
        """One more share of credit: the learner waited and admitted nothing (rejected or stale data used it)."""
        self._grants += 1
        self._new_weights.set()

    def set_share(self, fragments_per_version: int) -> None:
        """Change this worker's share of each batch (when other workers are gone)."""
        self.fragments_per_version = fragments_per_version
        self._new_weights.set()

    def stats(self) -> dict[str, Any]:
        """Steps sampled, seconds sampling and sending, fragments given up, whether this incarnation is a restart."""
        return {"steps": self.sampler.steps, "sample_s": self.sample_s, "send_s": self.send_s,
                "dropped": self.dropped, "restarted": self.restarted, "policy_version": self.sampler.policy_version}

    def stop(self) -> None:
        """Ask the loop to finish after the current fragment."""
        self._stop.set()

    def ping(self) -> int:
        """Liveness check: the process id of this incarnation."""
        return os.getpid()
