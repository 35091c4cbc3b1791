"""The learner side of a Ray run: ``learner.num_learners`` LearnerWorker actors, data-parallel over gloo.

Rollout worker ``i`` PUSHes to member ``i % N`` (its shard). Each update gathers every member's admitted fragments
(in rank order) onto every member, and each computes its share of every minibatch; the gradients are summed with
``torch.distributed`` (:mod:`distirl.nets.collective`), so all members hold identical weights after each step and
``learner.train_batch_size`` stays the global batch. One member (N = 1) is the same path without a collective.

A lost member (its process or node) is restarted by Ray; the survivors roll back the step that failed, the new
incarnation loads a survivor's state (or, when every member was lost, the latest checkpoint in the object store),
the group forms again on a new port and the lost member's workers reconnect to its new endpoint.
"""
from __future__ import annotations

import logging
import math
import time
from typing import Any

import ray
from ray.exceptions import ActorUnavailableError, GetTimeoutError, RayActorError, RayTaskError

from distirl.actors.cluster import wait_placed
from distirl.actors.learner_worker import LearnerWorker
from distirl.rl.admission import FragmentSpec
from distirl.transport.auth import Endpoint
from distirl.transport.channel import TransportConfig

log = logging.getLogger(__name__)

SUMMED = ("received_messages", "admitted_fragments", "bytes_received", "learner_wait_s", "learner_update_s")
"""Counters each member keeps for its own socket; the group reports their sums (``rejected_*`` / ``refused_*``
too). The algorithm's counters (env steps, stale drops) are the same on every member."""


class MemberLost(RuntimeError):
    """A member of the learner group died (or its collective failed); the group has recovered."""


class LearnerGroup:
    """N learner actors that act as one learner."""

    def __init__(self, *, size: int, learner_kwargs: dict[str, Any], transport: TransportConfig, multi_node: bool,
                 spec: FragmentSpec, options: list[dict[str, Any]], asked: str, max_restarts: int,
                 collective_timeout_s: float) -> None:
        self.size, self.batch = size, int(learner_kwargs["learner"].train_batch_size)
        self.max_restarts, self.collective_timeout_s = max_restarts, collective_timeout_s
        self.members = [LearnerWorker.options(max_restarts=max_restarts, max_task_retries=0, **options[r]).remote(
            learner_kwargs=learner_kwargs, transport=transport, multi_node=multi_node, spec=spec, rank=r)
            for r in range(size)]
        names = ["the learner"] if size == 1 else [f"learner {r}" for r in range(size)]
        try:
            self.pids = wait_placed(self.members, [m.ping.remote() for m in self.members], names, asked=asked)
            self._form()
        except BaseException:
            self.kill()
            raise
        self.restarts = 0
        self._pending = 0                   # steps the algorithm holds from earlier steps (same on every member)
        self.recovery_s: list[float] = []
        self.state_ref: Any = None          # the latest checkpoint, in the object store

    @property
    def lead(self) -> Any:
        """Member 0: weights, evaluations and checkpoints come from it (every member holds the same)."""
        return self.members[0]

    def _form(self) -> None:
        """(Re)form the gloo group; nothing to form for one member."""
        if self.size == 1:
            return
        address = ray.get(self.lead.rendezvous.remote())
        ray.get([m.join_group.remote(address, self.size, self.collective_timeout_s) for m in self.members])

    def owner(self, worker: int) -> int:
        """The member that rollout worker ``worker`` sends to."""
        return worker % self.size

    def endpoints(self, num_workers: int) -> list[Endpoint]:
        """Each rollout worker's endpoint (its member's address and keys)."""
        return ray.get([self.members[self.owner(i)].endpoint.remote(i) for i in range(num_workers)])

    def _all(self, method: str, *args: Any) -> list[Any]:
        """``method(*args)`` on every member; a lost member (or a failed collective) is recovered and raised as
        :class:`MemberLost`."""
        refs = [getattr(m, method).remote(*args) for m in self.members]
        results, lost = [], False
        for ref in refs:
            try:
                results.append(ray.get(ref))
            except RayActorError as exc:
                log.warning("learner group: a member died in %s (%s)", method, type(exc).__name__)
                lost = True
            except RayTaskError as exc:     # a collective that failed because a peer went; anything else raises
                if self.size == 1 or not isinstance(exc.cause, RuntimeError):
                    raise
                log.warning("learner group: a collective failed in %s (%s)", method, exc.cause)
                lost = True
        if lost:
            self.recover()
            raise MemberLost(method)
        return results

    def train_step(self, timeout_s: float) -> dict[str, Any] | None:
        """Collect a global batch over the members' sockets and update on every member; None when ``timeout_s``
        passed without one (or a member was lost and the group recovered)."""
        deadline = time.monotonic() + timeout_s
        if self._restarted_unseen():        # Ray restarted a member between two calls: nothing failed, yet its
            self.recover()                  # state is gone and the workers push to its old socket
            self._pending = 0
            return None
        try:
            while True:
                want = math.ceil(max(0, self.batch - self._pending) / self.size)
                held = self._all("collect", max(0.0, deadline - time.monotonic()), want)
                self._pending = held[0][1]
                if sum(h for h, _ in held) + self._pending >= self.batch:
                    metrics = self._all("step")
                    if metrics[0] is not None:      # the same decision on every member
                        self._pending = 0
                        return self._merge(metrics[0], metrics)
                if time.monotonic() >= deadline:
                    return None
        except MemberLost:
            self._pending = 0
            return None

    def _restarted_unseen(self) -> bool:
        """True when a member's process is not the one the group last formed with (or it does not answer)."""
        try:
            return ray.get([m.ping.remote() for m in self.members]) != list(self.pids)
        except RayActorError:
            return True

    def _merge(self, lead: dict[str, Any], each: list[dict[str, Any]]) -> dict[str, Any]:
        """Member 0's metrics with the per-socket counters summed over the group."""
        out = dict(lead)
        for key in lead:
            if key in SUMMED or key.startswith(("rejected_", "refused_")):
                out[key] = sum(m.get(key, 0) for m in each)
        out["num_learners"] = self.size
        return out

    def counters(self) -> dict[str, Any]:
        """Transport and staleness counters of the group."""
        try:
            each = self._all("counters")
        except MemberLost:
            each = self._all("counters")
        return self._merge(each[0], each)

    def silent_actors(self, for_s: float) -> list[int]:
        """Workers with nothing admitted by their member in the last ``for_s`` seconds."""
        silent = ray.get([m.silent_actors.remote(for_s) for m in self.members])
        return sorted(i for r, ids in enumerate(silent) for i in ids if self.owner(i) == r)

    def call_lead(self, method: str, *args: Any) -> Any:
        """``method(*args)`` on member 0, recovering the group once if it was lost."""
        try:
            return ray.get(getattr(self.lead, method).remote(*args))
        except RayActorError:
            self.recover()
            return ray.get(getattr(self.lead, method).remote(*args))

    def state(self) -> bytes:
        """Checkpoint bytes (member 0's), also kept in the object store for a restart."""
        data = self.call_lead("state")
        self.state_ref = ray.put(data)
        return data

    def load_state(self, data: bytes) -> int:
        """Restore a checkpoint on every member; returns its policy version."""
        self.state_ref = ray.put(data)
        return self._all("load_state", self.state_ref)[0]

    def _wait_alive(self, r: int, deadline: float) -> int:
        """Member ``r``'s process id once it answers."""
        while True:
            try:
                return ray.get(self.members[r].ping.remote(), timeout=max(1.0, deadline - time.monotonic()))
            except (ActorUnavailableError, GetTimeoutError, RayActorError):
                if time.monotonic() > deadline:
                    raise RuntimeError(f"learner {r} did not come back within the restart timeout") from None
                time.sleep(0.5)

    def recover(self, timeout_s: float = 120.0) -> int:
        """Bring every member back to one state after a loss; returns the restored policy version."""
        t0 = time.monotonic()
        self.restarts += 1
        if self.restarts > self.max_restarts:
            raise RuntimeError(f"the learner group lost a member {self.restarts} times "
                               f"(workers.learner_max_restarts = {self.max_restarts})")
        pids = [self._wait_alive(r, t0 + timeout_s) for r in range(self.size)]
        survivors = [r for r in range(self.size) if pids[r] == self.pids[r]]
        fresh = [r for r in range(self.size) if r not in survivors]
        log.warning("learner group: members %s restarted, %s survived", fresh, survivors)
        for r in survivors:
            ray.get(self.members[r].leave_group.remote())
        source = ray.get(self.members[survivors[0]].state.remote()) if survivors else self.state_ref
        if source is not None:
            ray.get([self.members[r].load_state.remote(source) for r in fresh])
        self.pids = pids
        self._form()
        self.recovery_s.append(time.monotonic() - t0)
        return int(ray.get(self.lead.get_weights.remote())[0])

    def drain(self, timeout_ms: int) -> None:
        """Let every member take what its senders still push (at close)."""
        for ref in [m.drain.remote(timeout_ms) for m in self.members]:
            try:
                ray.get(ref)
            except RayActorError:
                log.warning("a learner was gone at close")

    def kill(self) -> None:
        """Kill every member."""
        for m in self.members:
            ray.kill(m)
