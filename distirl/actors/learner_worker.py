"""Ray actor around :class:`~distirl.rl.learner.Learner`: PULLs fragments, updates, serves weights."""
from __future__ import annotations

import time
from typing import Any

import numpy as np
import ray

from distirl.rl.admission import AdmissionGate, FragmentSpec, rejection_counters
from distirl.rl.offpolicy import make_learner
from distirl.transport.auth import Endpoint
from distirl.transport.channel import TrajectoryReceiver, TransportConfig, message_limit


def bind_host(multi_node: bool) -> str:
    """Loopback on one node; on several, the address Ray itself uses for this node."""
    if not multi_node:
        return "127.0.0.1"
    node_id = ray.get_runtime_context().get_node_id()
    return next(n["NodeManagerAddress"] for n in ray.nodes() if n["NodeID"] == node_id)


@ray.remote
class LearnerWorker:
    """The central learner: one PULL socket (Curve, a message limit derived from the fragment), the admission
    gate, the algorithm, the policy versions."""

    def __init__(self, *, learner_kwargs: dict[str, Any], transport: TransportConfig, multi_node: bool,
                 spec: FragmentSpec) -> None:
        self.learner = make_learner(**learner_kwargs)
        self.receiver = TrajectoryReceiver(bind_host(multi_node), transport,
                                           max_bytes=message_limit(transport, spec.expected_bytes()),
                                           senders=spec.num_actors)
        self.gate = AdmissionGate(spec)
        self.wait_s = 0.0
        self.update_s = 0.0

    def endpoint(self, actor_id: int = 0) -> Endpoint:
        """Address and the keys rollout worker ``actor_id`` connects with."""
        return self.receiver.endpoint_for(actor_id)

    def _take(self, timeout_ms: int) -> bool:
        """Receive one message and admit it if it passes both gates; False when nothing arrived."""
        fragment = self.receiver.recv(timeout_ms)
        if fragment is None:
            return False
        if self.gate.admit(fragment, self.learner.version, self.receiver.last_sender):
            self.learner.add(fragment)
        return True

    def train_step(self, timeout_s: float = 30.0) -> dict[str, Any] | None:
        """Pull until a batch is ready, then update; None when ``timeout_s`` passed without one."""
        t0 = time.perf_counter()
        deadline = t0 + timeout_s
        while not self.learner.ready():
            left_ms = int(max(0.0, deadline - time.perf_counter()) * 1000)
            if left_ms == 0:
                self.wait_s += time.perf_counter() - t0
                return None
            self._take(min(left_ms, 200))
        t1 = time.perf_counter()
        metrics = self.learner.update()
        t2 = time.perf_counter()
        self.wait_s += t1 - t0
        self.update_s += t2 - t1
        metrics.update(self.counters(), update_s=t2 - t1, wait_s=t1 - t0)
        return metrics

    def drain(self, timeout_ms: int = 100) -> int:
        """Receive and admit whatever is queued (no update); returns fragments taken."""
        n = 0
        while self._take(timeout_ms):
            n += 1
        return n

    def consume(self, seconds: float) -> dict[str, float]:
        """Sampling-only mode: receive and decode for ``seconds``, count steps, keep nothing."""
        steps = messages = 0
        decode_s = 0.0
        t0 = time.perf_counter()
        while (now := time.perf_counter()) - t0 < seconds:
            if not self.receiver.poll(int(1000 * (seconds - (now - t0))) + 1):
                continue
            d0 = time.perf_counter()
            fragment = self.receiver.recv(0)
            decode_s += time.perf_counter() - d0
            if fragment is not None:
                steps += fragment.num_steps
                messages += 1
        return {"steps": steps, "messages": messages, "recv_decode_s": decode_s,
                "seconds": time.perf_counter() - t0}

    def counters(self) -> dict[str, Any]:
        """Transport and staleness counters."""
        dec = self.receiver.decoder
        out = {"received_messages": dec.received, "admitted_fragments": self.gate.admitted,
               "bytes_received": self.receiver.bytes_received, "dropped_stale": self.learner.dropped_stale,
               "env_steps": self.learner.env_steps, "learner_wait_s": self.wait_s, "learner_update_s": self.update_s}
        out.update(rejection_counters(dec.rejected, self.gate.rejected, self.receiver.refused))
        return out

    def silent_actors(self, for_s: float) -> list[int]:
        """Workers with nothing admitted in the last ``for_s`` seconds."""
        return self.gate.silent_actors(for_s)

    def get_weights(self) -> tuple[int, dict[str, np.ndarray]]:
        """(version, weights) for a broadcast."""
        return self.learner.version, self.learner.weights()

    def evaluate(self, episodes: int | None = None) -> float:
        """Evaluation return of the current policy."""
        return self.learner.evaluate(episodes)

    def state(self) -> bytes:
        """Checkpoint bytes."""
        return self.learner.state()

    def load_state(self, data: bytes) -> int:
        """Restore a checkpoint; returns the restored version."""
        self.learner.load_state(data)
        return self.learner.version
