"""MPC planner actors: K ``PlannerWorker`` s hold the dynamics model (weights by version) and either score
shards of every candidate population or run independent optimiser restarts; ``PlannerPool`` merges them
and is a :class:`~distirl.planning.mpc.Planner` for the controller.
"""
from __future__ import annotations

import os
from typing import Any

import numpy as np
import ray

from distirl.actors.cluster import PLACE_TIMEOUT_S, ensure_ray, place
from distirl.planning.dynamics import DynamicsConfig, DynamicsModel
from distirl.planning.mpc import LocalPlanner, PlannerConfig, SequenceSpace, sequence_cost
from distirl.planning.optimizers import OptResult, make_optimizer


def start_ray(address: str | None) -> None:
    """Join ``address`` (``local``: a new private instance) without a dashboard, unless Ray is up already."""
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)


@ray.remote
class PlannerWorker:
    """One planner process: the environment's planning task, a model copy and a local optimiser."""

    def __init__(self, *, env: str, env_kwargs: dict[str, Any], model_config: DynamicsConfig,
                 planner: PlannerConfig, lower: np.ndarray, upper: np.ndarray, state_dim: int, action_dim: int,
                 seed: int, torch_threads: int = 1) -> None:
        import gymnasium as gym
        import torch

        import distirl.envs  # noqa: F401
        from distirl.planning.tasks import make_task

        torch.set_num_threads(torch_threads)
        self.task = make_task(gym.make(env, **env_kwargs))
        self.model = DynamicsModel(state_dim=state_dim, action_dim=action_dim, config=model_config, seed=seed)
        self.config = planner
        self.planner = LocalPlanner(model=self.model, task=self.task, config=planner, lower=lower, upper=upper)
        self.version = -1

    def set_weights(self, payload: tuple[int, dict[str, np.ndarray]]) -> int:
        """Adopt ``(version, weights)``; returns the version now held."""
        version, weights = payload
        self.model.set_weights(weights, version)
        self.version = version
        return version

    def _check(self, version: int) -> None:
        if version != self.version:
            raise RuntimeError(f"planner worker holds model version {self.version}, asked for {version}")

    def score(self, version: int, obs: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        """Costs ``(p,)`` of a shard ``(p, H, A)`` of candidates from ``obs`` under model ``version``."""
        self._check(version)
        return sequence_cost(self.model, self.task, obs, candidates, self.config)

    def optimize(self, version: int, obs: np.ndarray, init: np.ndarray | None, seed: int, budget: int
                 ) -> tuple[np.ndarray, float, int]:
        """One independent optimiser run with ``budget`` evaluations: ``(best, cost, evaluations)``."""
        self._check(version)
        res = self.planner.plan(obs, init, np.random.default_rng(seed), budget=budget)
        return res.best, res.cost, res.evaluations

    def ping(self) -> int:
        """Process id (liveness)."""
        return os.getpid()


class PlannerPool:
    """K planner actors behind the controller's :class:`~distirl.planning.mpc.Planner` interface.

    ``mode="shard"``: the optimiser runs here and each population is split into K contiguous shards scored
    concurrently; ``mode="restarts"``: each actor runs the optimiser on ``budget // K`` with its own seed and
    the lowest cost wins.
    """

    def __init__(self, *, num_planners: int, mode: str, env: str, env_kwargs: dict[str, Any],
                 model_config: DynamicsConfig, planner: PlannerConfig, lower: np.ndarray, upper: np.ndarray,
                 state_dim: int, action_dim: int, seed: int, cpus: float = 1.0, address: str | None = None,
                 place_timeout_s: float = PLACE_TIMEOUT_S) -> None:

        if num_planners < 1:
            raise ValueError(f"actors.num_planners must be >= 1 for a pool, got {num_planners}")
        if mode not in ("shard", "restarts"):
            raise ValueError(f"actors.mode must be 'shard' or 'restarts', got {mode!r}")
        if mode == "restarts" and planner.budget // num_planners < planner.population:
            raise ValueError(f"actors.mode=restarts: budget {planner.budget} / {num_planners} planners is below "
                             f"planner.population {planner.population}")
        ensure_ray(address)
        self.mode, self.config = mode, planner
        self.workers = [
            PlannerWorker.options(num_cpus=cpus).remote(
                env=env, env_kwargs=dict(env_kwargs), model_config=model_config, planner=planner, lower=lower,
                upper=upper, state_dim=state_dim, action_dim=action_dim, seed=seed + i)
            for i in range(num_planners)
        ]
        place(self.workers, "planner actor", cpus, place_timeout_s)
        self.space = SequenceSpace(planner, lower, upper)
        self.optimizer = make_optimizer(planner.optimizer_config())
        self.version = -1

    def set_weights(self, weights: dict[str, np.ndarray], version: int) -> None:
        """Publish the model's weights once in the object store; wait until every actor holds ``version``."""
        ref = ray.put((version, weights))
        ray.get([w.set_weights.remote(ref) for w in self.workers])
        self.version = version

    def score(self, obs: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        """Costs of a whole population, scored as K shards concurrently and concatenated in order."""
        shards = np.array_split(candidates, len(self.workers))
        refs = [w.score.remote(self.version, obs, s) for w, s in zip(self.workers, shards) if len(s)]
        return np.concatenate(ray.get(refs))

    def plan(self, obs: np.ndarray, init: np.ndarray | None, rng: np.random.Generator) -> OptResult:
        """Best sequence from ``obs``: sharded scoring or independent restarts, by ``mode``."""
        if self.mode == "shard":
            return self.space.search(self.optimizer, lambda x: self.score(obs, x), init, rng)
        share = self.config.budget // len(self.workers)
        seeds = rng.integers(0, 2 ** 31 - 1, len(self.workers))
        out = ray.get([w.optimize.remote(self.version, obs, init, int(s), share)
                       for w, s in zip(self.workers, seeds)])
        best, cost, _ = min(out, key=lambda r: r[1])
        return OptResult(best=best, cost=float(cost), evaluations=int(sum(r[2] for r in out)))

    def close(self) -> None:
        """Kill the actors."""
        for w in self.workers:
            ray.kill(w)
