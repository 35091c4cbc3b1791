"""Sampling-only measurement: N unthrottled rollout workers PUSH to a learner that only receives."""
from __future__ import annotations

from typing import Any

import ray

from distirl.actors.cluster import ensure_ray
from distirl.actors.learner_worker import LearnerWorker
from distirl.actors.rollout_worker import RolloutWorker
from distirl.actors.runner import backend_kwargs, fragment_spec


def system_sampling(cfg: Any, workers: int, seconds: float) -> dict[str, float]:
    """Sampling-only run: N Ray rollout workers (unthrottled) PUSH to a learner that only receives."""
    ensure_ray(None)
    learner_kwargs, sampler_kwargs = backend_kwargs(cfg, workers)
    learner = LearnerWorker.remote(learner_kwargs=learner_kwargs, transport=cfg.transport, multi_node=False,
                                   spec=fragment_spec(cfg, workers))
    endpoints = ray.get([learner.endpoint.remote(i) for i in range(workers)])
    actors = [RolloutWorker.options(num_cpus=min(1.0, 2 / workers)).remote(
        transport=cfg.transport, endpoint=endpoints[i], fragments_per_version=0, **kw)
        for i, kw in enumerate(sampler_kwargs)]
    weights = learner.get_weights.remote()
    ray.get([a.set_weights.remote(weights) for a in actors])
    runs = [a.run.remote() for a in actors]
    ray.get(learner.consume.remote(3.0))  # warm-up: imports, env construction, first fragments
    before = ray.get([a.stats.remote() for a in actors])
    got = ray.get(learner.consume.remote(seconds))
    after = ray.get([a.stats.remote() for a in actors])
    for a in actors:
        a.stop.remote()
    ray.get(learner.consume.remote(1.0))
    ray.wait(runs, num_returns=len(runs), timeout=10)
    for a in actors + [learner]:
        ray.kill(a)
    sample_s = sum(b["sample_s"] - a["sample_s"] for a, b in zip(before, after))
    send_s = sum(b["send_s"] - a["send_s"] for a, b in zip(before, after))
    steps_sampled = sum(b["steps"] - a["steps"] for a, b in zip(before, after))
    return {"steps_per_s": got["steps"] / got["seconds"],
            "send_fraction": send_s / max(sample_s, 1e-9),
            "recv_decode_s_per_step": got["recv_decode_s"] / max(got["steps"], 1),
            "learner_busy_fraction": got["recv_decode_s"] / got["seconds"],
            "sample_s_per_step": sample_s / max(steps_sampled, 1)}
