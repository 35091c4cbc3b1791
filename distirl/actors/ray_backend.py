"""Ray backend: N restartable RolloutWorkers PUSH to one LearnerWorker over ZeroMQ."""
from __future__ import annotations

import logging
import os
from typing import Any

import ray
from ray.exceptions import RayActorError

from distirl.actors.learner_worker import LearnerWorker
from distirl.actors.rollout_worker import RolloutWorker
from distirl.transport.channel import TransportConfig

log = logging.getLogger(__name__)


def ensure_ray(address: str | None) -> None:
    """Join ``address`` (e.g. ``auto``) or start a local instance sized to this machine."""
    if ray.is_initialized():
        return
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address:
        ray.init(address=address, log_to_driver=True)
    else:
        ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=True)


class RayBackend:
    """Owns the actors; restarts are Ray's (``max_restarts``), re-joining the stream is ours."""

    def __init__(self, *, learner_kwargs: dict[str, Any], sampler_kwargs: list[dict[str, Any]],
                 transport: TransportConfig, max_restarts: int, worker_cpus: float, learner_cpus: float,
                 step_timeout_s: float, address: str | None = None, fragments_per_version: int = 0,
                 lookahead: int = 1) -> None:
        ensure_ray(address)
        alive = [n for n in ray.nodes() if n.get("Alive")]
        self.learner = LearnerWorker.options(num_cpus=learner_cpus).remote(
            learner_kwargs=learner_kwargs, transport=transport, multi_node=len(alive) > 1)
        self.endpoint = ray.get(self.learner.endpoint.remote())
        if worker_cpus <= 0:
            worker_cpus = min(1.0, ray.cluster_resources().get("CPU", 1.0) / max(1, len(sampler_kwargs)))
        self.workers = [
            RolloutWorker.options(num_cpus=worker_cpus, max_restarts=max_restarts, max_task_retries=0).remote(
                transport=transport, endpoint=self.endpoint, fragments_per_version=fragments_per_version,
                lookahead=lookahead, **kw)
            for kw in sampler_kwargs
        ]
        self.max_restarts = max_restarts
        self.restarts = 0
        self.worker_restarts = [0] * len(self.workers)
        self.dead: set[int] = set()
        self.step_timeout_s = step_timeout_s
        self._weights = None
        self.broadcast()
        self.runs = {i: w.run.remote() for i, w in enumerate(self.workers)}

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
            except RayActorError as exc:
                self.restarts += 1
                self.worker_restarts[i] += 1
                if 0 <= self.max_restarts < self.worker_restarts[i]:
                    log.error("worker %d is dead for good: %s", i, exc)
                    self.dead.add(i)
                    del self.runs[i]
                    continue
                log.warning("worker %d died (%s); it rejoins after Ray restarts it", i, type(exc).__name__)
                self.workers[i].set_weights.remote(self._weights)
                self.runs[i] = self.workers[i].run.remote()

    def train_step(self) -> dict[str, Any]:
        """One learner update, checking worker health while waiting."""
        while True:
            self.check_workers()
            metrics = ray.get(self.learner.train_step.remote(self.step_timeout_s))
            if metrics is not None:
                metrics["restarts"] = self.restarts
                return metrics
            log.warning("no batch within %.0f s; checking workers", self.step_timeout_s)

    def evaluate(self, episodes: int | None = None) -> float:
        """Evaluation return of the current policy (on the learner)."""
        return ray.get(self.learner.evaluate.remote(episodes))

    def state(self) -> bytes:
        """Checkpoint bytes from the learner."""
        return ray.get(self.learner.state.remote())

    def load_state(self, data: bytes) -> None:
        """Restore a checkpoint on the learner and rebroadcast."""
        ray.get(self.learner.load_state.remote(data))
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
        ray.get(self.learner.drain.remote(200))
        ray.wait(list(self.runs.values()), num_returns=len(self.runs), timeout=5)
        for w in self.workers:
            ray.kill(w)
        ray.kill(self.learner)
