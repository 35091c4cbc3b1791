"""Ray backend: N restartable RolloutWorkers PUSH over ZeroMQ to a learner group of one or more LearnerWorkers
(:mod:`distirl.actors.learner_group`; placed by :mod:`distirl.actors.cluster`)."""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from typing import Any

import ray
from ray.exceptions import ActorUnavailableError, GetTimeoutError, RayActorError, RayTaskError

from distirl.actors.cluster import (
    describe_request,
    ensure_ray,
    fit_bundle,
    learner_gpus,
    pinned,
    trial_bundle_cpus,
    wait_placed,
)
from distirl.actors.evaluation_worker import EvaluationWorker
from distirl.actors.learner_group import LearnerGroup
from distirl.actors.rollout_worker import RolloutWorker
from distirl.config import ConfigError
from distirl.rl.admission import SEQ_STRIDE, FragmentSpec
from distirl.rl.offpolicy import policy_kind
from distirl.transport.channel import TransportConfig

log = logging.getLogger(__name__)

class RayBackend:
    """Owns the actors; restarts are Ray's (``max_restarts``), re-joining the stream is ours."""

    def __init__(self, *, learner_kwargs: dict[str, Any], sampler_kwargs: list[dict[str, Any]],
                 transport: TransportConfig, spec: FragmentSpec, max_restarts: int, worker_cpus: float,
                 learner_cpus: float, step_timeout_s: float, stall_timeout_s: float = 300.0,
                 address: str | None = None, fragments_per_version: int = 0, lookahead: int = 1,
                 learner_max_restarts: int = 3, collective_timeout_s: float = 60.0) -> None:
        ensure_ray(address)
        self.multi_node = len([n for n in ray.nodes() if n.get("Alive")]) > 1
        n = len(sampler_kwargs)
        size = int(learner_kwargs["learner"].num_learners)
        bundles = trial_bundle_cpus(n, size)
        if bundles is None:  # a plain run: ask what the config says (workers default to a share of the cluster)
            total = ray.cluster_resources().get("CPU", 1.0)
            if worker_cpus <= 0:
                worker_cpus = min(1.0, total / max(1, n))
            cpus = [learner_cpus] * size + [worker_cpus] * n
            if sum(cpus) > total + 1e-9:
                raise ConfigError(f"this run asks for {describe_request(cpus)}, but the Ray cluster has {total:g} "
                                  "CPUs in all: lower workers.worker_cpus, workers.learner_cpus or --workers")
            where: list[dict[str, Any]] = [{} for _ in cpus]
        else:  # a sweep trial: each actor in its own bundle of the trial's placement group, asking no more than it
            cpus = [fit_bundle(learner_cpus if i < size else worker_cpus, b) for i, b in enumerate(bundles[1:])]
            where = [{"scheduling_strategy": pinned(i + 1)} for i in range(size + n)]
        asked = describe_request(cpus)
        learner_cfg = learner_kwargs["learner"]
        gpus = learner_gpus(learner_cfg.device, size, in_trial=bundles is not None)
        # inside its actor a learner sees only the GPU Ray gave it (cuda:0), or none
        learner_kwargs = learner_kwargs | {"learner": dataclasses.replace(learner_cfg,
                                                                          device="cuda" if gpus else "cpu")}
        self.learners = LearnerGroup(
            size=size, learner_kwargs=learner_kwargs, transport=transport, multi_node=self.multi_node, spec=spec,
            options=[dict(num_cpus=cpus[r], num_gpus=gpus, **where[r]) for r in range(size)], asked=asked,
            max_restarts=learner_max_restarts, collective_timeout_s=collective_timeout_s)
        self.workers: list[Any] = []
        try:
            self.endpoints = self.learners.endpoints(n)     # each worker's member and keys
            self.endpoint = self.endpoints[0]
            self.workers = [
                RolloutWorker.options(num_cpus=cpus[size + i], max_restarts=max_restarts, max_task_retries=0,
                                      **where[size + i]).remote(
                    transport=transport, endpoint=self.endpoints[i], fragments_per_version=fragments_per_version,
                    lookahead=lookahead, **kw)
                for i, kw in enumerate(sampler_kwargs)
            ]
            wait_placed(self.workers, [w.ping.remote() for w in self.workers],
                        [f"rollout worker {i}" for i in range(n)], asked=asked)
        except BaseException:
            self.learners.kill()
            for actor in self.workers:
                ray.kill(actor)
            raise
        self.fragments_per_version = fragments_per_version
        self.max_restarts = max_restarts
        self.restarts = 0
        self.worker_restarts = [0] * len(self.workers)
        self.dead: set[int] = set()
        self.step_timeout_s = step_timeout_s
        self.stall_timeout_s = stall_timeout_s
        self.credit_grants = 0
        self._recoveries = 0            # learner-group recoveries the workers have been pointed through
        self._admitted = 0
        self._weights = None
        evaluation = learner_kwargs.get("evaluation")
        self.evaluator = EvaluationWorker.options(num_cpus=0).remote(
            env=learner_kwargs["env"], policy=learner_kwargs["policy"], evaluation=evaluation,
            seed=learner_kwargs.get("seed", 0), kind=policy_kind(learner_kwargs["learner"].algorithm),
        ) if evaluation is not None and evaluation.asynchronous else None
        self.broadcast()
        self.runs = {i: w.run.remote() for i, w in enumerate(self.workers)}

    @property
    def learner(self) -> Any:
        """The learner actor (member 0 of the group)."""
        return self.learners.lead

    @property
    def learner_restarts(self) -> int:
        """Times the learner group lost a member and recovered."""
        return self.learners.restarts

    @property
    def recovery_s(self) -> list[float]:
        """Seconds each learner recovery took."""
        return self.learners.recovery_s

    def broadcast(self) -> None:
        """Publish the learner's weights once in the object store; every worker fetches that object."""
        self._weights = self.learner.get_weights.remote()
        for i, w in enumerate(self.workers):
            if i not in self.dead:
                w.set_weights.remote(self._weights)

    def check_workers(self) -> None:
        """Relaunch the loop of every worker whose incarnation died; Ray restarts the process."""
        refs = list(self.runs.values())
        if not refs:
            raise RuntimeError("every rollout worker is dead")
        done, _ = ray.wait(refs, num_returns=len(refs), timeout=0)
        for ref in done:
            i = next(k for k, v in self.runs.items() if v == ref)
            try:
                ray.get(ref)
                log.info("worker %d finished its loop", i)
                del self.runs[i]
                continue
            except RayTaskError as exc:  # the loop raised (an env error): restart the process
                log.warning("worker %d raised %s; restarting it", i, exc.cause.__class__.__name__)
                old_pid = self._ping(i)
                ray.kill(self.workers[i], no_restart=False)
                self._rejoin(i, old_pid)
            except RayActorError as exc:  # died or unavailable: Ray restarts the process
                log.warning("worker %d died (%s)", i, type(exc).__name__)
                self._rejoin(i, None)

    def _ping(self, i: int, timeout_s: float = 10.0) -> int | None:
        try:
            return ray.get(self.workers[i].ping.remote(), timeout=timeout_s)
        except (RayActorError, GetTimeoutError):
            return None

    def _rejoin(self, i: int, old_pid: int | None) -> None:
        """Count a restart of worker ``i`` and relaunch its loop in the new incarnation."""
        self.restarts += 1
        self.worker_restarts[i] += 1
        if 0 <= self.max_restarts < self.worker_restarts[i]:
            self._bury(i)
        else:
            self._relaunch(i, old_pid)

    def _relaunch(self, i: int, old_pid: int | None) -> None:
        """Once worker ``i`` answers from a process other than ``old_pid``, resend weights and loop."""
        if not self._wait_alive(i, old_pid):
            self._bury(i)
            return
        self.workers[i].connect.remote(self.endpoints[i])    # a new incarnation starts with its first endpoint
        self.workers[i].set_weights.remote(self._weights)
        self.runs[i] = self.workers[i].run.remote(seq_base=self.worker_restarts[i] * SEQ_STRIDE)

    def _bury(self, i: int) -> None:
        log.error("worker %d is gone for good; continuing without it", i)
        self.dead.add(i)
        del self.runs[i]
        self._reshare()

    def _wait_alive(self, i: int, old_pid: int | None, timeout_s: float = 60.0) -> bool:
        """Wait until worker ``i`` answers from a process other than ``old_pid``; False if it never does."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                pid = ray.get(self.workers[i].ping.remote(), timeout=max(1.0, deadline - time.monotonic()))
                if pid != old_pid:
                    return True
            except (ActorUnavailableError, GetTimeoutError):
                pass
            except RayActorError:
                return False
            time.sleep(0.2)
        return False

    def _reshare(self) -> None:
        """Spread the dead workers' share of each batch over the live ones."""
        if self.fragments_per_version <= 0:
            return
        live = [i for i in range(len(self.workers)) if i not in self.dead]
        if not live:
            raise RuntimeError("every rollout worker is dead")
        share = math.ceil(self.fragments_per_version * len(self.workers) / len(live))
        for i in live:
            self.workers[i].set_share.remote(share)

    def train_step(self) -> dict[str, Any]:
        """One learner update, checking worker health while waiting. When a wait admits nothing, every live
        worker gets another share of credit (what rejected or stale data used up); no update for
        ``stall_timeout_s`` is a RuntimeError naming the silent workers."""
        started = time.monotonic()
        while True:
            self.check_workers()
            metrics = self.learners.train_step(self.step_timeout_s)
            self._reconnect()
            if metrics is not None:
                self._admitted = int(metrics["admitted_fragments"])
                metrics.update(restarts=self.restarts, credit_grants=self.credit_grants,
                               learner_restarts=self.learner_restarts)
                return metrics
            counters = self.learners.counters()
            self._reconnect()
            if int(counters["admitted_fragments"]) == self._admitted:
                self.grant_credit()
            self._admitted = int(counters["admitted_fragments"])
            if time.monotonic() - started > self.stall_timeout_s:
                silent = self.learners.silent_actors(self.stall_timeout_s)
                rejected = {k: v for k, v in counters.items() if k.startswith(("rejected_", "refused_")) and v}
                raise RuntimeError(f"no learner update for {self.stall_timeout_s:.0f} s (workers.stall_timeout_s): "
                                   f"workers {silent} sent nothing admissible in that time; dead workers "
                                   f"{sorted(self.dead)}; kept out so far: {rejected or 'nothing'}")
            log.debug("no batch within %.1f s; checking workers", self.step_timeout_s)

    def grant_credit(self) -> None:
        """Give every live worker one more share of a batch under the credit rule."""
        if self.fragments_per_version <= 0:
            return
        self.credit_grants += 1
        for i, w in enumerate(self.workers):
            if i not in self.dead:
                w.grant.remote()

    def _reconnect(self) -> None:
        """After the learner group recovered: point every worker at its member's new endpoint and rebroadcast."""
        if self._recoveries == self.learners.restarts:
            return
        self._recoveries = self.learners.restarts
        version = int(ray.get(self.learner.get_weights.remote())[0])
        self.endpoints = self.learners.endpoints(len(self.workers))
        self.endpoint = self.endpoints[0]
        for i, w in enumerate(self.workers):
            if i not in self.dead:
                w.connect.remote(self.endpoints[i], version)
        self._admitted = 0
        self.broadcast()
        log.warning("the learner is back at policy version %d after %.1f s", version, self.recovery_s[-1])

    def evaluate(self, episodes: int | None = None) -> float:
        """Evaluation return of the current policy (on the learner)."""
        value = self.learners.call_lead("evaluate", episodes)
        self._reconnect()
        return value

    def evaluate_async(self, episodes: int | None = None) -> Any | None:
        """Start evaluating the last broadcast weights on the evaluation actor; a handle for
        :meth:`evaluation_result`, or None without an evaluation actor (``eval.asynchronous: false``)."""
        if self.evaluator is None:
            return None
        return self.evaluator.evaluate.remote(self._weights, episodes)

    def evaluation_result(self, handle: Any, wait: bool = False) -> tuple[int, float] | None:
        """``(policy version, mean return)`` of a started evaluation, or None while it runs (``wait``: block)."""
        done, _ = ray.wait([handle], timeout=None if wait else 0)
        return ray.get(handle) if done else None

    def state(self) -> bytes:
        """Checkpoint bytes from the learner (also kept in the object store for a learner restart)."""
        data = self.learners.state()
        self._reconnect()
        return data

    def load_state(self, data: bytes) -> None:
        """Restore a checkpoint on the learner and rebroadcast."""
        self.learners.load_state(data)
        self.broadcast()

    def worker_stats(self) -> list[dict[str, Any]]:
        """Per-worker counters (sampling and sending seconds)."""
        out = []
        for i, w in enumerate(self.workers):
            if i in self.dead:
                continue
            try:
                out.append(ray.get(w.stats.remote(), timeout=10))
            except Exception as exc:  # a worker that is restarting answers nothing useful
                log.warning("no stats from worker %d: %s", i, exc)
        return out

    def close(self) -> None:
        """Stop the loops, let the learner drain what they were sending, and kill the actors."""
        for w in self.workers:
            w.stop.remote()
        self.learners.drain(200)
        ray.wait(list(self.runs.values()), num_returns=len(self.runs), timeout=5)
        for w in self.workers:
            ray.kill(w)
        if self.evaluator is not None:
            ray.kill(self.evaluator)
        self.learners.kill()
