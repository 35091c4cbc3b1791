"""MPC on the environment's own physics (``EnvModel``) in place of a learned model: the ceiling of an optimiser and
planning setting, which separates optimiser error from model error.

``python -m distirl.bench.mpc_reference --env distirl/BallBalancer-v0 --action-repeat 10 --horizon 20
--optimizer cem --budget 500 --population 100 [--episodes 3] [--set terminal_penalty=50 ...]``

Episodes use the mpc job's evaluation seeds (10,000,000 + i). Prints one JSON object on its last line.
"""
from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch

import distirl.envs  # noqa: F401
from distirl.planning.dynamics import EnvModel
from distirl.planning.loop import LocalCollector
from distirl.planning.mpc import LocalPlanner, MPCController, PlannerConfig
from distirl.planning.optimizers import CEMConfig
from distirl.planning.tasks import make_task

_FLOAT_KEYS = ("gamma", "terminal_penalty", "safety_scale")


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", required=True)
    p.add_argument("--action-repeat", type=int, default=1)
    p.add_argument("--horizon", type=int, default=20)
    p.add_argument("--optimizer", default="cem")
    p.add_argument("--budget", type=int, default=500)
    p.add_argument("--population", type=int, default=100)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--action-max", type=float, default=0.0, help="planner bounds +-this (0: the action space)")
    p.add_argument("--keep-mean", action="store_true", help="CEM scores its current mean in every population")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help=f"planner settings among {_FLOAT_KEYS}")
    args = p.parse_args(argv)
    extra = {}
    for item in args.set:
        key, _, value = item.partition("=")
        if key not in _FLOAT_KEYS:
            p.error(f"--set {item}: key must be one of {_FLOAT_KEYS}")
        extra[key] = float(value)
    torch.set_num_threads(1)
    env = gym.make(args.env)
    lo, hi = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    if args.action_max:
        lo, hi = np.full_like(lo, -args.action_max), np.full_like(hi, args.action_max)
    cfg = PlannerConfig(optimizer=args.optimizer, horizon=args.horizon, budget=args.budget,
                        population=args.population, cem=CEMConfig(keep_mean=args.keep_mean), **extra)
    planner = LocalPlanner(model=EnvModel(env, args.action_repeat), task=make_task(env), config=cfg, lower=lo, upper=hi)
    collector = LocalCollector(env=env, controller=MPCController(planner=planner, config=cfg),
                               action_repeat=args.action_repeat, lower=lo, upper=hi)
    t0 = time.perf_counter()
    eps = collector.collect("mpc", [10_000_000 + i for i in range(args.episodes)])
    res = {"env": args.env, "action_repeat": args.action_repeat, "horizon": args.horizon, "optimizer": args.optimizer,
           "budget": args.budget, "population": args.population, "keep_mean": args.keep_mean, **extra,
           "returns": [round(e.ret, 2) for e in eps], "return_mean": float(np.mean([e.ret for e in eps])),
           "terminated": int(sum(e.terminated for e in eps)), "wall_s": time.perf_counter() - t0}
    print(json.dumps(res))
    return res


if __name__ == "__main__":
    main()
