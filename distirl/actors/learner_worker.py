"""Ray actor around :class:`~distirl.rl.learner.Learner`: PULLs fragments, updates, serves weights; one member
of a learner group (:mod:`distirl.actors.learner_group`)."""
from __future__ import annotations

import os
import socket
import time
from typing import Any

import numpy as np
import ray

from distirl.nets.collective import GlooGroup, Solo
from distirl.rl.admission import AdmissionGate, FragmentSpec, rejection_counters
from distirl.rl.offpolicy import make_learner
from distirl.transport.auth import Endpoint
from distirl.transport.channel import (
    TrajectoryReceiver,
    TransportConfig,
    message_limit,
    pack_fragments,
    unpack_fragments,
)
from distirl.types import Fragment


def bind_host(multi_node: bool) -> str:
    """Loopback on one node; on several, the address Ray itself uses for this node."""
    if not multi_node:
        return "127.0.0.1"
    node_id = ray.get_runtime_context().get_node_id()
    return next(n["NodeManagerAddress"] for n in ray.nodes() if n["NodeID"] == node_id)


def free_port(host: str) -> int:
    """A TCP port free on ``host`` right now."""
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def group_step(learner: Any, group: GlooGroup | Solo, mine: list[Fragment], max_bytes: int) -> dict[str, Any] | None:
    """Gather every member's admitted fragments (``mine`` is this one's), admit them in rank order under the
    staleness rule and update when a batch is ready (the same decision on every member); None when it is not. A
    collective that fails (a member lost) restores the state from before the step, drops the step's fragments and
    raises, so the survivors stay identical."""
    before = learner.state() if group.world_size > 1 else None
    try:
        if group.world_size > 1:
            parts = group.all_gather_bytes(pack_fragments(mine))
            fragments = [f for part in parts for f in unpack_fragments(part, max_bytes)]
        else:
            fragments = mine
        for fragment in fragments:
            learner.add(fragment)
        return learner.update() if learner.ready() else None
    except RuntimeError:
        if before is not None:
            learner.load_state(before)
            learner.discard_pending()
        raise


@ray.remote
class LearnerWorker:
    """One learner: a PULL socket (Curve, a message limit derived from the fragment), the admission gate, the
    algorithm, the policy versions. Admitted fragments wait in an inbox; :meth:`step` hands every member's inbox
    (all-gathered, in rank order) to the algorithm, so all members of a group update on the same global batch."""

    def __init__(self, *, learner_kwargs: dict[str, Any], transport: TransportConfig, multi_node: bool,
                 spec: FragmentSpec, rank: int = 0) -> None:
        self.learner = make_learner(**learner_kwargs)
        self.balance = bool(learner_kwargs["learner"].balance_rows)
        self.multi_node, self.rank = multi_node, rank
        self.max_bytes = message_limit(transport, spec.expected_bytes())
        self.receiver = TrajectoryReceiver(bind_host(multi_node), transport, max_bytes=self.max_bytes,
                                           senders=spec.num_actors)
        self.gate = AdmissionGate(spec, self.learner.check_behaviour)
        self.group: GlooGroup | Solo = Solo()
        self.inbox: list[Fragment] = []
        self.inbox_steps = 0
        self.waited = 0.0           # seconds collecting since the last update
        self.wait_s = 0.0
        self.update_s = 0.0

    def ping(self) -> int:
        """This incarnation's process id."""
        return os.getpid()

    def endpoint(self, actor_id: int = 0) -> Endpoint:
        """Address and the keys rollout worker ``actor_id`` connects with."""
        return self.receiver.endpoint_for(actor_id)

    def rendezvous(self) -> str:
        """An address for the group's rendezvous on this member's host (member 0 serves it)."""
        host = bind_host(self.multi_node)
        return f"{host}:{free_port(host)}"

    def join_group(self, address: str, world_size: int, timeout_s: float) -> int:
        """Form the gloo group with the other members (blocks until all join); returns this process id."""
        self.leave_group()
        self.group = GlooGroup(address, self.rank, world_size, timeout_s, balance=self.balance)
        self.learner.join(self.group)
        return os.getpid()

    def leave_group(self) -> None:
        """Leave the group (its collectives fail once a member is lost)."""
        if isinstance(self.group, GlooGroup):
            self.group.close()
            self.group = Solo()
            self.learner.join(self.group)

    def _take(self, timeout_ms: int) -> bool:
        """Receive one message and keep it in the inbox if it passes both gates; False when nothing arrived."""
        fragment = self.receiver.recv(timeout_ms)
        if fragment is None:
            return False
        if self.gate.admit(fragment, self.learner.version, self.receiver.last_sender):
            self.inbox.append(fragment)
            self.inbox_steps += fragment.num_steps
        return True

    def collect(self, timeout_s: float, want_steps: int) -> tuple[int, int]:
        """Pull until the inbox holds ``want_steps`` env steps or ``timeout_s`` passed; returns (inbox steps, the
        algorithm's pending steps)."""
        t0 = time.perf_counter()
        deadline = t0 + timeout_s
        while self.inbox_steps < want_steps:
            left_ms = int(max(0.0, deadline - time.perf_counter()) * 1000)
            if left_ms == 0:
                break
            self._take(min(left_ms, 200))
        self.waited += time.perf_counter() - t0
        self.wait_s += time.perf_counter() - t0
        return self.inbox_steps, self.learner.pending_steps

    def step(self) -> dict[str, Any] | None:
        """:func:`group_step` on this member's inbox (which it empties)."""
        t0 = time.perf_counter()
        mine, self.inbox, self.inbox_steps = self.inbox, [], 0
        metrics = group_step(self.learner, self.group, mine, self.max_bytes)
        if metrics is None:
            return None
        self.update_s += time.perf_counter() - t0
        metrics.update(self.counters(), update_s=time.perf_counter() - t0, wait_s=self.waited)
        self.waited = 0.0
        return metrics

    def drain(self, timeout_ms: int = 100) -> int:
        """Receive and admit whatever is queued into the inbox (no update); returns fragments taken."""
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
