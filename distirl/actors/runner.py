"""The driver loop shared by the serial and Ray backends: update, broadcast, evaluate, log, checkpoint."""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from distirl.actors.evaluations import Evaluations, best_logged_eval
from distirl.actors.resume import read_checkpoint
from distirl.config import ConfigError, RunConfig
from distirl.envs.make import EnvConfig, spaces_of
from distirl.lifecycle import as_interrupted, raise_on_signals, write_atomic
from distirl.nets.checkpoint import CheckpointError
from distirl.nets.device import resolve_device
from distirl.nets.policy import PolicyConfig
from distirl.rl.admission import FragmentSpec
from distirl.rl.evaluation import EvalConfig
from distirl.rl.learner import LearnerConfig
from distirl.rl.offpolicy import OFF_POLICY, policy_kind
from distirl.rl.pcl import PCLConfig
from distirl.rl.pcl_learner import check_pcl_env
from distirl.rl.ppo import PPOConfig
from distirl.rl.reinforce import ReinforceConfig
from distirl.rl.rollout import RolloutConfig
from distirl.rl.sac import SACConfig
from distirl.rl.td3 import TD3Config
from distirl.rl.trpo import TRPOConfig
from distirl.transport.channel import TransportConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class WorkersConfig:
    """How many rollout workers, their resources, restarts and injected faults."""

    num_workers: int = 2
    """Rollout workers (``--workers`` overrides)."""
    max_restarts: int = 3
    """Ray restarts per worker; -1 for unlimited."""
    learner_max_restarts: int = 3
    """Ray restarts of the learner actor; each restores the latest checkpoint and the workers reconnect."""
    worker_cpus: float = 0.0
    """CPUs reserved per worker; 0 means min(1, cluster CPUs / workers)."""
    learner_cpus: float = 0.0
    """CPUs reserved for the learner (0 lets it share the machine)."""
    step_timeout_s: float = 2.0
    """A learner update waits this long for data before the driver checks worker health again (and, when nothing
    was admitted meanwhile, grants every worker another share of credit)."""
    stall_timeout_s: float = 300.0
    """No learner update for this long is an error that names the silent workers (never a silent hang)."""
    fail_worker: int = -1
    """Fault injection: index of a worker whose sampler raises at ``fail_at_step`` (tests)."""
    fail_at_step: int = -1
    """Fault injection: the step at which that worker raises."""

    def __post_init__(self) -> None:
        if self.num_workers < 1:
            raise ValueError(f"workers.num_workers must be >= 1, got {self.num_workers}")
        if self.step_timeout_s <= 0 or self.stall_timeout_s <= self.step_timeout_s:
            raise ValueError(f"workers.step_timeout_s ({self.step_timeout_s}) must be > 0 and below "
                             f"workers.stall_timeout_s ({self.stall_timeout_s})")


POLICY_SECTIONS = ("ppo", "trpo", "reinforce", "sac", "td3", "pcl")
"""Config sections of the policy optimisers, each named like the ``learner.algorithm`` that uses it."""


@dataclass(frozen=True)
class RLJobConfig:
    """A policy-optimisation job: PPO, TRPO, REINFORCE, SAC, TD3 or PCL (``learner.algorithm``) on one environment
    with N rollout workers."""

    job: str = "ppo"
    run: RunConfig = RunConfig()
    env: EnvConfig = EnvConfig()
    policy: PolicyConfig = PolicyConfig()
    ppo: PPOConfig = PPOConfig()
    trpo: TRPOConfig = TRPOConfig()
    reinforce: ReinforceConfig = ReinforceConfig()
    sac: SACConfig = SACConfig()
    td3: TD3Config = TD3Config()
    pcl: PCLConfig = PCLConfig()
    rollout: RolloutConfig = RolloutConfig()
    learner: LearnerConfig = LearnerConfig()
    eval: EvalConfig = EvalConfig()
    transport: TransportConfig = TransportConfig()
    workers: WorkersConfig = WorkersConfig()

    def __post_init__(self) -> None:
        if self.job in ("trpo", "reinforce", "sac", "td3", "pcl") and self.learner.algorithm != self.job:
            raise ValueError(f"job {self.job!r} needs learner.algorithm: {self.job}, got {self.learner.algorithm!r}")

    def unused_sections(self) -> dict[str, str]:
        """The policy optimisers' sections that ``learner.algorithm`` does not pick."""
        return {name: f"learner.algorithm: {name}" for name in POLICY_SECTIONS if name != self.learner.algorithm}


class Backend(Protocol):
    """What the driver loop needs from a backend."""

    restarts: int

    def train_step(self) -> dict[str, Any]: ...
    def broadcast(self) -> None: ...
    def evaluate(self, episodes: int | None = None) -> float: ...
    def state(self) -> bytes: ...
    def load_state(self, data: bytes) -> None: ...
    def close(self) -> None: ...


def backend_kwargs(cfg: RLJobConfig, num_workers: int,
                   learner_extra: dict[str, Any] | None = None) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Constructor arguments of the learner and of each sampler (seeds offset by worker index);
    ``learner_extra`` adds learner arguments (reward learner factory, expert data, policy warm start)."""
    algorithm = cfg.learner.algorithm
    off_policy = algorithm in OFF_POLICY
    own_section = off_policy or algorithm == "pcl"
    sections = {algorithm: getattr(cfg, algorithm)} if own_section else dict(ppo=cfg.ppo, trpo=cfg.trpo,
                                                                             reinforce=cfg.reinforce)
    learner_kwargs = dict(env=cfg.env, policy=cfg.policy, learner=cfg.learner, evaluation=cfg.eval,
                          seed=cfg.run.seed, **sections, **(learner_extra or {}))
    random_steps = math.ceil(getattr(cfg, algorithm).learning_starts / num_workers) if off_policy else 0
    sampler_kwargs = [
        dict(env=cfg.env, policy=cfg.policy, rollout=cfg.rollout, actor_id=i, seed=cfg.run.seed + 1000 * (i + 1),
             fail_at_step=cfg.workers.fail_at_step if i == cfg.workers.fail_worker else -1,
             kind=policy_kind(algorithm), random_steps=random_steps)
        for i in range(num_workers)
    ]
    return learner_kwargs, sampler_kwargs


def fragment_spec(cfg: RLJobConfig, num_workers: int) -> FragmentSpec:
    """What the learner admits from ``num_workers`` workers: the env's spaces and the configured fragment."""
    obs_space, act_space = spaces_of(cfg.env)
    discrete = isinstance(act_space, gym.spaces.Discrete)
    return FragmentSpec(obs_shape=tuple(obs_space.shape), action_shape=() if discrete else tuple(act_space.shape),
                        num_actions=int(act_space.n) if discrete else 0, num_envs=cfg.env.num_envs,
                        fragment_length=cfg.rollout.fragment_length, num_actors=num_workers)


def fragments_per_version(cfg: RLJobConfig, num_workers: int) -> int:
    """Each worker's share of one train batch, in fragments (0 when throttling is off)."""
    if not cfg.rollout.throttle:
        return 0
    steps = cfg.rollout.fragment_length * cfg.env.num_envs * num_workers
    return max(1, math.ceil(cfg.learner.train_batch_size / steps))


def make_backend(cfg: RLJobConfig, *, num_workers: int, serial: bool, address: str | None,
                 learner_extra: dict[str, Any] | None = None) -> Backend:
    """The serial backend, or the Ray backend on a local or joined cluster."""
    learner_kwargs, sampler_kwargs = backend_kwargs(cfg, num_workers, learner_extra)
    spec = fragment_spec(cfg, num_workers)
    w = cfg.workers
    if serial:
        from distirl.actors.serial import SerialBackend

        if cfg.learner.num_learners > 1:
            raise ConfigError(f"learner.num_learners: {cfg.learner.num_learners} needs Ray; a serial run has one "
                              "learner (drop --serial or set learner.num_learners: 1)")

        try:
            resolve_device(cfg.learner.device)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        return SerialBackend(learner_kwargs=learner_kwargs, sampler_kwargs=sampler_kwargs, spec=spec,
                             transport=cfg.transport, stall_timeout_s=w.stall_timeout_s)
    from distirl.actors.ray_backend import RayBackend

    return RayBackend(learner_kwargs=learner_kwargs, sampler_kwargs=sampler_kwargs, transport=cfg.transport, spec=spec,
                      max_restarts=w.max_restarts, worker_cpus=w.worker_cpus, learner_cpus=w.learner_cpus,
                      step_timeout_s=w.step_timeout_s, stall_timeout_s=w.stall_timeout_s, address=address,
                      learner_max_restarts=w.learner_max_restarts,
                      collective_timeout_s=cfg.learner.collective_timeout_s,
                      fragments_per_version=fragments_per_version(cfg, num_workers),
                      lookahead=cfg.learner.max_policy_lag)


def _progress(total: int, initial: int, enabled: bool) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="step", dynamic_ncols=True, smoothing=0.1)


def train(backend: Backend, cfg: RLJobConfig, folder: Any, *, resume: Path | None = None,
          progress: bool = True) -> dict[str, Any]:
    """Run updates until the step budget, the wall limit or the target return; return summary keys.

    ``checkpoints/last.pt`` holds the latest state, ``checkpoints/best.pt`` the state at the best evaluation (both
    written atomically). On SIGINT / SIGTERM a last checkpoint is written and :class:`Interrupted` carries the
    summary so far.

    With ``resume``, the backend restores ``last.pt`` and the update count (the cadence of ``eval.every_updates``
    and ``run.checkpoint_every``) continues from its policy version, one per update; the rows logged after the
    checkpoint are dropped (those updates are redone) and ``wall_s`` goes on from the checkpoint's. The serial
    backend then continues bit for bit (:mod:`distirl.actors.serial`); the Ray backend restores the learner only:
    its workers are separate, asynchronous processes that start fresh episodes."""
    raise_on_signals()          # again: joining Ray may have replaced the handlers
    run = cfg.run
    ckpt = folder.checkpoints / "last.pt"
    updates0, env_steps0, wall0 = 0, 0, 0.0
    if resume is not None:
        data, tree = read_checkpoint(ckpt)
        try:
            backend.load_state(data)
        except CheckpointError as exc:      # run_training checked it first (check_resume_checkpoint); other callers
            raise ConfigError(f"--resume: {ckpt}: {exc}") from None
        updates0, env_steps0 = int(tree["version"]), int(tree["env_steps"])     # load_state checked both
        del data, tree
        wall0 = folder.rewind(env_steps0)       # rows after the checkpoint are redone; wall_s continues
    start = time.perf_counter()
    bar = _progress(run.total_env_steps, env_steps0, progress)
    metrics: dict[str, Any] = {}
    best, best_at = best_logged_eval(folder.rows) if resume is not None else (-math.inf, (env_steps0, 0))
    evals = Evaluations(backend, folder.checkpoints / "best.pt", best, best_at)
    last_eval, updates, env_steps = math.nan, updates0, env_steps0
    try:
        while env_steps < run.total_env_steps:
            metrics = backend.train_step()
            backend.broadcast()
            updates += 1
            env_steps = int(metrics["env_steps"])
            elapsed = time.perf_counter() - start
            metrics["wall_s"] = wall0 + elapsed
            metrics["env_steps_per_s"] = (env_steps - env_steps0) / max(elapsed, 1e-9)
            if updates % cfg.eval.every_updates == 0:
                evals.request(int(metrics["policy_version"]), env_steps)
            done = evals.collect()
            if done is not None:
                last_eval = metrics["eval_return"] = done[0]
                metrics["eval_policy_version"], metrics["eval_env_steps"] = done[1], done[2]
            folder.log(env_steps, metrics)
            if bar is not None:
                bar.update(env_steps - bar.n)
                bar.set_postfix(sps=f"{metrics['env_steps_per_s']:.0f}", eval=f"{last_eval:.1f}",
                                v=metrics["policy_version"])
            if updates % run.checkpoint_every == 0:
                write_atomic(ckpt, backend.state())
            if last_eval >= cfg.eval.target_return:
                log.info("target return %.1f reached at %d steps", cfg.eval.target_return, env_steps)
                break
            if run.max_wall_s and elapsed > run.max_wall_s:
                log.info("wall limit of %.0f s reached", run.max_wall_s)
                break
        wall = time.perf_counter() - start
        done = evals.collect(wait=True)
        if done is not None:
            folder.log(env_steps, {"eval_return": done[0], "eval_policy_version": done[1], "eval_env_steps": done[2],
                                   "wall_s": wall0 + wall})
        final_eval = backend.evaluate()
        write_atomic(ckpt, backend.state())
    except KeyboardInterrupt as caught:         # SIGINT / SIGTERM (through Ray's wait as a plain KeyboardInterrupt)
        exc = as_interrupted(caught)
        write_atomic(ckpt, backend.state())
        wall = time.perf_counter() - start
        exc.summary = _summary(cfg, backend, metrics, eval_return=last_eval, best=evals.best, best_at=evals.best_at,
                               env_steps=env_steps, env_steps0=env_steps0, wall=wall, updates=updates - updates0)
        if exc is caught:
            raise
        raise exc from caught
    finally:
        if bar is not None:
            bar.close()
    version = int(metrics.get("policy_version", 0))
    evals.note(final_eval, env_steps, version)
    folder.log(env_steps, {"env_steps": env_steps, "eval_return": final_eval, "policy_version": version,
                           "wall_s": wall0 + wall})
    folder.plot("eval_return", x="step", title=f"{cfg.job} on {cfg.env.id}")
    return _summary(cfg, backend, metrics, eval_return=final_eval, best=evals.best, best_at=evals.best_at,
                    env_steps=env_steps, env_steps0=env_steps0, wall=wall, updates=updates - updates0)


RL_SUMMARY_KEYS = ("eval_return", "best_eval_return", "best_eval_env_steps", "best_eval_policy_version",
                   "env_steps", "train_wall_s", "env_steps_per_s", "restarts", "learner_restarts",
                   "dropped_messages", "dropped_stale", "nonfinite_updates", "policy_version", "updates",
                   "credit_grants", "num_workers", "rejected_*", "refused_*")
"""The numbers an RL run's summary holds (:func:`_summary`, :func:`run_rl_job`); ``rejected_<reason>`` and
``refused_<what>`` count what the learner kept out."""


def _summary(cfg: RLJobConfig, backend: Backend, metrics: dict[str, Any], *, eval_return: float, best: float,
             best_at: tuple[int, int], env_steps: int, env_steps0: int, wall: float, updates: int) -> dict[str, Any]:
    """The summary keys of an RL run from the driver loop's state."""
    kept_out = {k: int(v) for k, v in metrics.items() if k.startswith(("rejected_", "refused_"))}
    return {
        **kept_out,
        "eval_return": eval_return,
        "best_eval_return": best,
        "best_eval_env_steps": best_at[0],
        "best_eval_policy_version": best_at[1],
        "env_steps": env_steps,
        "train_wall_s": wall,
        "env_steps_per_s": (env_steps - env_steps0) / max(wall, 1e-9),
        "restarts": backend.restarts,
        "learner_restarts": int(getattr(backend, "learner_restarts", 0)),
        "learner_recovery_s": [round(x, 2) for x in getattr(backend, "recovery_s", [])],
        "dropped_messages": int(metrics.get("dropped_messages", 0)),
        "dropped_stale": int(metrics.get("dropped_stale", 0)),
        "nonfinite_updates": int(metrics.get("nonfinite_updates", 0)),
        "policy_version": int(metrics.get("policy_version", 0)),
        "updates": updates,
        "env_id": cfg.env.id,
        "credit_grants": int(metrics.get("credit_grants", 0)),
    }


def check_off_policy_env(cfg: RLJobConfig) -> None:
    """SAC's and TD3's actors need a flat Box action space with finite bounds; a ConfigError says so."""
    _, act_space = spaces_of(cfg.env)
    if not isinstance(act_space, gym.spaces.Box) or len(act_space.shape) != 1 or \
            not (np.isfinite(act_space.low).all() and np.isfinite(act_space.high).all()):
        raise ConfigError(f"learner.algorithm: {cfg.learner.algorithm} needs a flat Box action space with finite "
                          f"bounds; env.id {cfg.env.id!r} has {act_space}")


def check_unfinished(cfg: RLJobConfig, rows: list[dict[str, Any]]) -> None:
    """A ConfigError when a run to resume has already reached its target return: it stopped there, and resuming
    would only train past the point where it was done."""
    best, (at, _) = best_logged_eval(rows)
    if best >= cfg.eval.target_return:
        raise ConfigError(f"--resume: the run already reached its target return (evaluation {best:.1f} at {at} env "
                          f"steps >= eval.target_return {cfg.eval.target_return:.1f}); to train on, raise "
                          "eval.target_return with --set (imitation jobs: imitation.target_score, which sets it)")


def run_rl_job(cfg: RLJobConfig, folder: Any, ctx: Any, learner_extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Entry point of RL jobs: pick the backend from the context, train, close.

    Callers validate their inputs (demonstrations, checkpoints) before this starts any actor."""
    if cfg.learner.algorithm in OFF_POLICY:
        check_off_policy_env(cfg)
    if cfg.learner.algorithm == "pcl":
        check_pcl_env(cfg.env)
    if ctx.resume is not None:
        check_unfinished(cfg, folder.rows)
    num_workers = ctx.num_workers(cfg.workers.num_workers)
    backend = make_backend(cfg, num_workers=num_workers, serial=ctx.serial, address=ctx.address,
                           learner_extra=learner_extra)
    try:
        summary = train(backend, cfg, folder, resume=ctx.resume, progress=ctx.progress)
    finally:
        backend.close()
    summary.update(num_workers=num_workers, serial=bool(ctx.serial))
    return summary
