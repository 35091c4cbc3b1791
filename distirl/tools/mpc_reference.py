"""MPC with a fixed model: the environment's own physics (``EnvModel``), or a learned model saved by an mpc run.

``python -m distirl.tools.mpc_reference --env distirl/BallBalancer-v0 --action-repeat 10 --horizon 20
--optimizer cem --budget 500 --population 100 [--episodes 3] [--exact-state] [--set terminal_penalty=50 ...]``: the
true physics in place of a model, the ceiling of an optimiser and planning setting (separates optimiser error from
model error). Without ``--exact-state`` the physics starts from a state guessed from the observation (the env's
``obs_to_state``: filtered velocities taken for true ones); with it, from the simulator's exact state (a perfect
model). Episodes use the mpc job's evaluation seeds of seed 0 (10,000,000 + i).

``python -m distirl.tools.mpc_reference --model runs/NAME [--episodes 10] [--set planner.budget=2000 ...]``: the
run's final model (``checkpoints/dynamics.npz``) under its ``config.yaml`` with mpc-job overrides, on the run's
evaluation seeds: planner settings compared on one fixed learned model, without relearning it.

Prints one JSON object on its last line.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import distirl.envs  # noqa: F401
from distirl.config import ConfigError
from distirl.jobs.mpc import cartpole_held, eval_seed_base, make_env, planner_bounds, second_half_deviation
from distirl.planning.dynamics import DynamicsModel, EnvModel
from distirl.planning.loop import LocalCollector
from distirl.planning.mpc import LocalPlanner, MPCController, PlannerConfig
from distirl.planning.optimizers import CEMConfig
from distirl.planning.tasks import make_task

_FLOAT_KEYS = ("gamma", "terminal_penalty", "safety_scale")
_PHYSICS_FLAGS = ("env", "action_repeat", "horizon", "optimizer", "budget", "population", "action_max", "keep_mean",
                  "init_std", "knots", "exact_state")


class FullStateObservation(gym.ObservationWrapper):
    """Observes ``(obs, exact simulator state)`` of a Quanser environment (for ``EnvModel(full_state=True)``)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        width = env.observation_space.shape[0] + env.unwrapped.state_dim
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (width,), np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.concatenate([observation, self.env.unwrapped.state]).astype(np.float32)


def physics_setup(args: argparse.Namespace, p: argparse.ArgumentParser) -> tuple[LocalCollector, list[int], dict]:
    """Collector planning on the env's physics from the command-line planner flags."""
    extra = {}
    for item in args.set:
        key, _, value = item.partition("=")
        if key not in _FLOAT_KEYS:
            p.error(f"--set {item}: key must be one of {_FLOAT_KEYS}")
        extra[key] = float(value)
    env = gym.make(args.env)
    if args.exact_state:
        if not hasattr(env.unwrapped, "dynamics"):
            p.error(f"--exact-state: {args.env} has no batch physics (the distirl/ Quanser ids have)")
        env = FullStateObservation(env)
    lo, hi = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    if args.action_max:
        lo, hi = np.full_like(lo, -args.action_max), np.full_like(hi, args.action_max)
    try:
        cfg = PlannerConfig(optimizer=args.optimizer, horizon=args.horizon, budget=args.budget, knots=args.knots,
                            population=args.population,
                            cem=CEMConfig(keep_mean=args.keep_mean, init_std=args.init_std), **extra)
    except ValueError as exc:
        p.error(str(exc))
    model = EnvModel(env, args.action_repeat, full_state=args.exact_state)
    planner = LocalPlanner(model=model, task=make_task(env), config=cfg, lower=lo, upper=hi)
    collector = LocalCollector(env=env, controller=MPCController(planner=planner, config=cfg),
                               action_repeat=args.action_repeat, lower=lo, upper=hi)
    info = {"env": args.env, "action_repeat": args.action_repeat, "horizon": args.horizon, "optimizer": args.optimizer,
            "budget": args.budget, "population": args.population, "keep_mean": args.keep_mean,
            "init_std": args.init_std, "knots": args.knots, "exact_state": args.exact_state, **extra}
    return collector, [eval_seed_base(0) + i for i in range(args.episodes)], info


def saved_model_setup(args: argparse.Namespace) -> tuple[LocalCollector, list[int], dict]:
    """Collector planning on a run's saved model under its config (with ``--set`` overrides)."""
    from distirl.jobs.training import resolve_config

    run = Path(args.model)
    config_path, weights = run / "config.yaml", run / "checkpoints" / "dynamics.npz"
    for f in (config_path, weights):
        if not f.is_file():
            raise ConfigError(f"--model {run}: no {f} (expected the folder of an mpc run)")
    _, cfg = resolve_config(config_path, args.set)
    env = make_env(cfg.env)
    lo, hi = planner_bounds(cfg.env, env.action_space)
    model = DynamicsModel(state_dim=int(env.observation_space.shape[0]), action_dim=int(env.action_space.shape[0]),
                          config=cfg.model, seed=cfg.run.seed)
    model.load(weights)
    planner = LocalPlanner(model=model, task=make_task(env), config=cfg.planner, lower=lo, upper=hi)
    controller = MPCController(planner=planner, config=cfg.planner, seed=cfg.run.seed, history=cfg.model.history,
                               action_dim=model.action_dim)
    collector = LocalCollector(env=env, controller=controller,
                               action_repeat=cfg.env.action_repeat, lower=lo, upper=hi)
    seeds = [eval_seed_base(cfg.run.seed) + i for i in range(args.episodes)]
    info = {"model": str(run), "env": cfg.env.id, "overrides": list(args.set), "action_repeat": cfg.env.action_repeat,
            "horizon": cfg.planner.horizon, "optimizer": cfg.planner.optimizer, "budget": cfg.planner.budget,
            "population": cfg.planner.population, "keep_mean": cfg.planner.cem.keep_mean,
            "predict_dtype": cfg.model.predict_dtype, "predict_path": model.predict_path}
    return collector, seeds, info


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default="", help="an mpc run folder: plan on its saved model (physics flags unused)")
    p.add_argument("--env")
    p.add_argument("--action-repeat", type=int, default=1)
    p.add_argument("--horizon", type=int, default=20)
    p.add_argument("--optimizer", default="cem")
    p.add_argument("--budget", type=int, default=500)
    p.add_argument("--population", type=int, default=100)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--action-max", type=float, default=0.0, help="planner bounds +-this (0: the action space)")
    p.add_argument("--keep-mean", action="store_true", help="CEM scores its current mean in every population")
    p.add_argument("--init-std", type=float, default=CEMConfig().init_std, help="CEM's first std (fraction of range)")
    p.add_argument("--knots", type=int, default=0, help="planner.knots (0: every step's action is searched)")
    p.add_argument("--exact-state", action="store_true", help="plan from the simulator's exact state")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help=f"physics: planner settings among {_FLOAT_KEYS}; --model: mpc job config keys")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    if args.model:
        given = [f for f in _PHYSICS_FLAGS if getattr(args, f) != p.get_default(f)]
        if given:
            p.error(f"--model takes planner settings as --set planner.KEY=VALUE, not --{given[0].replace('_', '-')}")
        collector, seeds, info = saved_model_setup(args)
    else:
        if not args.env:
            p.error("--env is required without --model")
        collector, seeds, info = physics_setup(args, p)
    t0 = time.perf_counter()
    eps = collector.collect("mpc", seeds)
    res = {**info, "returns": [round(e.ret, 2) for e in eps], "return_mean": float(np.mean([e.ret for e in eps])),
           "terminated": int(sum(e.terminated for e in eps)), "wall_s": time.perf_counter() - t0,
           "planning_ms_per_plan": sum(e.plan_ms for e in eps) / max(1, sum(e.plans for e in eps))}
    if info["env"].startswith("distirl/CartpoleSwing"):
        res["held_upright"] = cartpole_held(eps)
        res["second_half_max_deviation"] = [round(second_half_deviation(e), 3) for e in eps]
    print(json.dumps(res))
    return res


if __name__ == "__main__":
    main()
