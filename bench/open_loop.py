"""The best whole-episode plan found on the simulator's exact state: an estimate (a lower bound) of the best return
reachable from each evaluation episode's start, to set beside what a receding-horizon controller gets there.

``python -m bench.open_loop --env distirl/BallBalancer-v0 --action-repeat 10 --knots 50 --iterations 80
--population 1000 --episodes 2``: for each of the mpc job's evaluation seeds (run seed 0: 10,000,000 + i) one
action sequence covering the whole episode (at the decision rate, K knots linearly interpolated) is optimised by
CEM in three stages of narrowing search (initial std 0.3, 0.1, 0.03 of the range, each warm-started from the best
so far), on the environment's exact physics; the plan is then run open loop in the environment, every env step's
reward counted. Prints one JSON object on its last line.
"""
from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch

import distirl.envs  # noqa: F401
from distirl.jobs.mpc import eval_seed_base
from distirl.planning.dynamics import EnvModel
from distirl.planning.mpc import PlannerConfig, SequenceSpace, sequence_cost
from distirl.planning.optimizers import CEMConfig, make_optimizer
from distirl.planning.tasks import make_task
from distirl.tools.mpc_reference import FullStateObservation

STAGES = (0.3, 0.1, 0.03)
"""CEM's initial std in each stage, as a fraction of the action range."""


def best_open_loop_plan(env: gym.Env, model: EnvModel, z0: np.ndarray, *, decisions: int, knots: int,
                        iterations: int, population: int, terminal_penalty: float, seed: int) -> np.ndarray:
    """The lowest-cost plan ``(decisions, A)`` from model state ``z0`` found by the staged CEM search."""
    task = make_task(env)
    lo, hi = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    best, best_cost = None, np.inf
    for i, std in enumerate(STAGES):
        cfg = PlannerConfig(optimizer="cem", horizon=decisions, budget=iterations * population, population=population,
                            knots=knots, terminal_penalty=terminal_penalty,
                            cem=CEMConfig(keep_mean=True, init_std=std, elite_fraction=0.05))
        res = SequenceSpace(cfg, lo, hi).search(make_optimizer(cfg.optimizer_config()),
                                                lambda x: sequence_cost(model, task, z0, x, cfg), best,
                                                np.random.default_rng([seed, i]))
        if res.cost < best_cost:
            best, best_cost = res.best, res.cost
    return best


def play(env: gym.Env, plan: np.ndarray, seed: int, action_repeat: int) -> float:
    """Return of ``plan`` run open loop from ``reset(seed)``, each action held ``action_repeat`` env steps."""
    env.reset(seed=seed)
    ret = 0.0
    for a in plan:
        for _ in range(action_repeat):
            _, r, terminated, truncated, _ = env.step(a.astype(np.float32))
            ret += float(r)
            if terminated or truncated:
                return ret
    return ret


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", required=True)
    p.add_argument("--action-repeat", type=int, default=10)
    p.add_argument("--knots", type=int, default=50)
    p.add_argument("--iterations", type=int, default=80, help="CEM iterations per stage")
    p.add_argument("--population", type=int, default=1000)
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--terminal-penalty", type=float, default=50.0)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    env = FullStateObservation(gym.make(args.env))
    if env.spec is None or not env.spec.max_episode_steps:
        p.error(f"--env {args.env}: needs a time limit (the plan covers the whole episode)")
    decisions = -(-env.spec.max_episode_steps // args.action_repeat)
    model = EnvModel(env, args.action_repeat, full_state=True)
    returns, t0 = [], time.perf_counter()
    for i in range(args.episodes):
        seed = eval_seed_base(0) + i
        z0, _ = env.reset(seed=seed)
        plan = best_open_loop_plan(env, model, z0, decisions=decisions, knots=args.knots, iterations=args.iterations,
                                   population=args.population, terminal_penalty=args.terminal_penalty, seed=seed)
        returns.append(play(env, plan, seed, args.action_repeat))
    res = {"env": args.env, "action_repeat": args.action_repeat, "decisions": decisions, "knots": args.knots,
           "iterations": args.iterations, "population": args.population, "seeds": [eval_seed_base(0) + i for i in
           range(args.episodes)], "returns": [round(r, 2) for r in returns], "return_mean": float(np.mean(returns)),
           "wall_s": time.perf_counter() - t0}
    print(json.dumps(res))
    return res


if __name__ == "__main__":
    main()
