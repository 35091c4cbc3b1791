"""``job: mpc``: learned-dynamics MPC (Nagabandi et al. 2018) with RS / SA / ABC / CEM, optionally on planner actors.

Summary keys: ``optimizer``, ``eval_return`` (the mean of 10 episodes, also ``eval_return_mean``) and ``_std``,
``planning_ms_per_step``, ``candidates_per_s``, ``predict_path`` (how the model predicts on this CPU),
``model_one_step_mse`` and the H-step error on held-out episodes, ``env_steps``. The final model is written to
``checkpoints/dynamics.npz`` (``DynamicsModel.load``; ``python -m distirl.tools.mpc_reference --model RUN`` plans
on it).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import torch

from distirl.config import ConfigError, RunConfig
from distirl.jobs import Job, JobContext
from distirl.planning.dynamics import DynamicsConfig, DynamicsModel, prediction_errors
from distirl.planning.loop import Episode, LocalCollector, MBRLConfig, ModelBasedRL, as_pairs
from distirl.planning.mpc import LocalPlanner, MPCController, PlannerConfig, check_action_bounds
from distirl.planning.tasks import make_task
from distirl.runs import STEP_KEYS


@dataclass(frozen=True)
class MPCEnvConfig:
    """The controlled environment and the decision rate."""

    id: str = "Pendulum-v1"
    """Gymnasium id: Pendulum-v1 or a distirl/ Quanser id."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments for ``gymnasium.make``."""
    action_repeat: int = 1
    """Environment steps per decision (the action is held)."""
    max_episode_steps: int = 0
    """Override of the id's time limit; 0 keeps the registered one."""
    action_low: tuple[float, ...] = ()
    """Planner's lower action bounds; empty: the action space's."""
    action_high: tuple[float, ...] = ()
    """Planner's upper action bounds; empty: the action space's."""

    def __post_init__(self) -> None:
        import distirl.envs  # noqa: F401  (registers the distirl/ ids)
        from distirl.envs.make import check_env_id

        check_env_id(self.id)
        if self.action_repeat < 1:
            raise ValueError(f"env.action_repeat must be >= 1, got {self.action_repeat}")


@dataclass(frozen=True)
class PlannerActorsConfig:
    """Where episodes run (this process or rollout workers) and where candidates are scored (this process or
    K PlannerWorker actors)."""

    rollout_workers: int = 0
    """EpisodeWorker actors that run the random and MPC episodes in parallel and ship them over the ZeroMQ queue,
    each planning in its own process; 0 runs episodes in this process."""
    collector_cpus: float = 1.0
    """CPUs reserved per rollout worker."""
    num_planners: int = 0
    """PlannerWorker actors K; 0 scores in this process (the measured default, see docs/notes/mpc.md)."""
    mode: Literal["shard", "restarts"] = "shard"
    """``shard``: each actor scores a slice of every population; ``restarts``: each runs the optimiser
    on budget / K with its own seed and the best result wins."""
    planner_cpus: float = 1.0
    """CPUs reserved per actor."""

    def __post_init__(self) -> None:
        if self.rollout_workers < 0 or self.num_planners < 0:
            raise ValueError("actors.rollout_workers and actors.num_planners must be >= 0")
        if self.rollout_workers and self.num_planners:
            raise ValueError("actors.rollout_workers and actors.num_planners cannot both be > 0: rollout workers "
                             "plan in their own processes")


@dataclass(frozen=True)
class MPCJobConfig:
    """``job: mpc``."""

    job: str = "mpc"
    """Job name."""
    run: RunConfig = field(default_factory=RunConfig)
    """Run folder, seed."""
    env: MPCEnvConfig = field(default_factory=MPCEnvConfig)
    """Environment and decision rate."""
    model: DynamicsConfig = field(default_factory=DynamicsConfig)
    """Dynamics model."""
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    """Optimiser and receding horizon."""
    train: MBRLConfig = field(default_factory=MBRLConfig)
    """Data aggregation schedule and evaluation."""
    actors: PlannerActorsConfig = field(default_factory=PlannerActorsConfig)
    """Planner actors."""
    torch_threads: int = 1
    """Torch intra-op threads in this process."""


def env_kwargs(cfg: MPCEnvConfig) -> dict[str, Any]:
    """Keyword arguments for ``gymnasium.make(cfg.id, ...)``, the time-limit override included."""
    kwargs = dict(cfg.kwargs)
    if cfg.max_episode_steps:
        kwargs["max_episode_steps"] = cfg.max_episode_steps
    return kwargs


def make_env(cfg: MPCEnvConfig) -> gym.Env:
    """The environment of ``cfg``."""
    return gym.make(cfg.id, **env_kwargs(cfg))


def planner_bounds(cfg: MPCEnvConfig, space: gym.spaces.Box) -> tuple[np.ndarray, np.ndarray]:
    """The planner's action bounds (config or action space), checked against the action space."""
    dim = int(space.shape[0])
    lo = np.asarray(cfg.action_low, np.float64) if cfg.action_low else space.low.astype(np.float64)
    hi = np.asarray(cfg.action_high, np.float64) if cfg.action_high else space.high.astype(np.float64)
    try:
        lo, hi = check_action_bounds(lo, hi, dim)
    except ValueError as exc:
        raise ConfigError(f"env.action_low / env.action_high: {exc}") from None
    out = np.flatnonzero((lo < space.low - 1e-9) | (hi > space.high + 1e-9))
    if out.size:
        i = int(out[0])
        raise ConfigError(f"env.action_low / env.action_high: index {i} [{lo[i]}, {hi[i]}] leaves the action "
                          f"space [{space.low[i]}, {space.high[i]}]")
    return lo, hi


def eval_seed_base(seed: int) -> int:
    """First evaluation episode seed of run seed ``seed`` (episode i uses this + i; never trained on)."""
    return 10_000_000 + 1000 * seed


def with_workers(cfg: MPCJobConfig, workers: int | None) -> MPCJobConfig:
    """``cfg`` with ``--workers`` as its rollout workers (``actors.rollout_workers``); unchanged for None."""
    if workers is None:
        return cfg
    try:
        return replace(cfg, actors=replace(cfg.actors, rollout_workers=workers))
    except ValueError as exc:
        raise ConfigError(f"--workers {workers} (actors.rollout_workers): {exc}") from None


def run_mpc(cfg: MPCJobConfig, folder: Any, ctx: JobContext) -> dict[str, Any]:
    """Algorithm 1, then evaluation of the final controller; returns the summary keys."""
    cfg = with_workers(cfg, ctx.workers)
    torch.set_num_threads(cfg.torch_threads)
    env = make_env(cfg.env)
    if not isinstance(env.action_space, gym.spaces.Box):
        raise ConfigError(f"env.id: {cfg.env.id} has a non-continuous action space")
    lo, hi = planner_bounds(cfg.env, env.action_space)
    try:
        task = make_task(env)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    obs_dim, act_dim = int(env.observation_space.shape[0]), int(env.action_space.shape[0])
    model = DynamicsModel(state_dim=obs_dim, action_dim=act_dim, config=cfg.model, seed=cfg.run.seed)
    pool, closers = None, []
    if cfg.actors.rollout_workers > 0:
        from distirl.actors.mbrl_collector import RayCollector

        collector = RayCollector(num_workers=cfg.actors.rollout_workers, env_id=cfg.env.id,
                                 env_kwargs=env_kwargs(cfg.env), action_repeat=cfg.env.action_repeat,
                                 model_config=cfg.model, planner=cfg.planner, lower=lo, upper=hi,
                                 cpus=cfg.actors.collector_cpus, address=ctx.address)
        closers.append(collector.close)
    else:
        if cfg.actors.num_planners > 0:
            from distirl.actors.planner import PlannerPool

            pool = PlannerPool(num_planners=cfg.actors.num_planners, mode=cfg.actors.mode, env=cfg.env.id,
                               env_kwargs=cfg.env.kwargs, model_config=cfg.model, planner=cfg.planner, lower=lo,
                               upper=hi, state_dim=obs_dim, action_dim=act_dim, seed=cfg.run.seed,
                               cpus=cfg.actors.planner_cpus, address=ctx.address)
            closers.append(pool.close)
        planner = pool or LocalPlanner(model=model, task=task, config=cfg.planner, lower=lo, upper=hi)
        controller = MPCController(planner=planner, config=cfg.planner, seed=cfg.run.seed,
                                   history=cfg.model.history, action_dim=act_dim)
        collector = LocalCollector(env=env, controller=controller, action_repeat=cfg.env.action_repeat, lower=lo,
                                   upper=hi)
    on_trained = (lambda m: pool.set_weights(m.get_weights(), m.version)) if pool is not None else None
    mbrl = ModelBasedRL(collector=collector, model=model, config=cfg.train, seed=cfg.run.seed,
                        on_trained=on_trained)
    h_err = cfg.train.error_horizon or cfg.planner.horizon
    t_start = time.perf_counter()
    try:
        row = mbrl.collect_random()
        folder.log(mbrl.env_steps, row)
        for it in range(cfg.train.iterations):
            row = mbrl.iteration()
            row["iteration"] = it + 1
            if cfg.actors.rollout_workers > 0:
                row.update(collector.counters())            # what the episode gates kept out, so far
            if mbrl.heldout:
                row.update(prediction_errors(model, as_pairs(mbrl.heldout), h_err))
            folder.log(mbrl.env_steps, row)
        if cfg.train.iterations == 0:
            mbrl.train_model()
        decisions_before = sum(len(e.actions) for e in mbrl.data.episodes)
        t_eval = time.perf_counter()
        episodes = mbrl.evaluate(base_seed=eval_seed_base(cfg.run.seed))
        eval_s = time.perf_counter() - t_eval
    finally:
        for close in closers:
            close()
    model.save(folder.checkpoints / "dynamics.npz")
    returns = np.array([e.ret for e in episodes])
    err_heldout = prediction_errors(model, as_pairs(mbrl.heldout), h_err) if mbrl.heldout else {}
    err_eval = prediction_errors(model, as_pairs(episodes), h_err)
    folder.log(mbrl.env_steps, {"eval_return_mean": float(returns.mean()), "eval_return_std": float(returns.std())})
    if len(folder.rows) > 2:
        folder.plot(["mpc_return"], x="env_steps", filename="learning_curve.png",
                    title=f"MPC ({cfg.planner.optimizer}) on {cfg.env.id}")
    summary: dict[str, Any] = {
        "env_id": cfg.env.id,
        "optimizer": cfg.planner.optimizer,
        "eval_return": float(returns.mean()),
        "eval_return_mean": float(returns.mean()),
        "eval_return_std": float(returns.std()),
        "eval_returns": [float(r) for r in returns],
        "eval_terminated": int(sum(e.terminated for e in episodes)),
        "env_steps": int(mbrl.env_steps),
        "eval_env_steps": int(sum(e.env_steps for e in episodes)),
        **planning_stats(episodes),
        "eval_wall_s": float(eval_s),
        "train_wall_s": float(t_eval - t_start),
        "model_one_step_mse": err_heldout.get("one_step_mse", err_eval["one_step_mse"]),
        "model_error_heldout_random": err_heldout,
        "model_error_eval_episodes": err_eval,
        "error_horizon": h_err,
        "predict_path": model.predict_path,
        "train_transitions": len(mbrl.data),
        "decisions_before_eval": decisions_before,
        "planner_actors": cfg.actors.num_planners,
        "rollout_workers": cfg.actors.rollout_workers,
        "dropped_messages": 0,
        "restarts": 0,
        "unexpected_episodes": 0,
        # dropped_messages, rejected_<reason>, refused_handshakes, admitted_episodes, unexpected_episodes
        **(collector.counters() if cfg.actors.rollout_workers > 0 else {}),
    }
    if cfg.env.id.startswith("distirl/CartpoleSwing"):
        summary["cartpole_held_upright_episodes"] = cartpole_held(episodes)
        summary["cartpole_second_half_max_deviation"] = [second_half_deviation(e) for e in episodes]
    return summary


PLANNING_KEYS = ("planning_ms_per_step", "planning_ms_per_plan", "candidates_per_s", "evaluations_per_plan")
"""The keys of :func:`planning_stats`."""
COLLECTOR_KEYS = ("dropped_messages", "rejected_*", "refused_handshakes", "received_messages", "admitted_episodes",
                  "unexpected_episodes")
"""The counters of the Ray episode collector (``RayCollector.counters``), in the summary of a run with
``actors.rollout_workers > 0``."""
SUMMARY_KEYS = (*STEP_KEYS, "eval_return", "eval_return_mean", "eval_return_std", "eval_terminated", "eval_env_steps",
                *PLANNING_KEYS, "eval_wall_s", "train_wall_s", "model_one_step_mse", "error_horizon",
                "train_transitions", "decisions_before_eval", "planner_actors", "rollout_workers", *COLLECTOR_KEYS,
                "cartpole_held_upright_episodes")
"""The summary numbers of :func:`run_mpc` (``cartpole_held_upright_episodes`` on CartpoleSwing)."""


def planning_stats(episodes: list[Episode]) -> dict[str, float]:
    """Planning cost over ``episodes``: ms per decision step and per plan, candidates per second of planning."""
    ms = sum(e.plan_ms for e in episodes)
    plans = sum(e.plans for e in episodes)
    evals = sum(e.evaluations for e in episodes)
    decisions = sum(int(e.actions.shape[0]) for e in episodes)
    return {"planning_ms_per_step": ms / max(decisions, 1), "planning_ms_per_plan": ms / max(plans, 1),
            "candidates_per_s": evals / max(ms / 1e3, 1e-9), "evaluations_per_plan": evals / max(plans, 1)}


def second_half_deviation(episode: Episode) -> float:
    """Largest angle (rad) between the pole and upright over the decisions of the episode's second half."""
    th = np.arctan2(episode.obs[:, 1], episode.obs[:, 2])      # obs = (x, sin th, cos th, x_dot, th_dot)
    second = th[len(th) // 2:]
    return float(np.max(np.pi - np.abs(second))) if second.size else float(np.pi)


def cartpole_held(episodes: list[Episode], tol: float = 0.2) -> int:
    """Episodes not terminated whose pole stays within ``tol`` rad of upright at every decision of their second
    half (issue 6's CartpoleSwing criterion)."""
    return sum(1 for e in episodes if not e.terminated and second_half_deviation(e) < tol)


JOBS = {"mpc": Job(config_cls=MPCJobConfig, run=run_mpc, workers="actors.rollout_workers", summary_keys=SUMMARY_KEYS)}
