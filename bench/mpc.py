"""MPC candidate scoring: one process batched vs the seed's one-candidate-at-a-time loop vs K planner actors.

``python -m bench.mpc [--env distirl/Qube-v0] [--hidden 64,128,256] [--population 500,2000]
[--dtype float32,bfloat16] [--threads 1] [--repeats 5] [--actors 1,2]``

Measures candidate evaluations per second of a (P, H, A) population on a dynamics MLP, batched vs the seed's
one-candidate loop over the same weights (in float32, its fastest form), for each listed width, prediction dtype
(``model.predict_dtype``) and population; then, on the first of each, the latency of one full plan (``budget``
evaluations, i.e. one control step's planning) for the local batched planner, K = 1, 2 shard actors and K = 2
independent restarts. Prints one JSON object on its last line.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import gymnasium as gym
import numpy as np
import torch

import distirl.envs  # noqa: F401
from distirl.hardware import cpu_info
from distirl.planning.dynamics import DynamicsConfig, DynamicsModel
from distirl.planning.mpc import LocalPlanner, PlannerConfig, sequence_cost
from distirl.planning.tasks import make_task


def loop_cost(model: DynamicsModel, task, obs0: np.ndarray, seq: np.ndarray) -> float:
    """The seed's way: one candidate, one model call per step (a (1, D) batch)."""
    s, total = obs0[None].astype(np.float32), 0.0
    for t in range(seq.shape[0]):
        s2 = model.predict(s, seq[t:t + 1])
        total -= float(task.reward(s.astype(np.float64), seq[t:t + 1], s2.astype(np.float64))[0])
        s = s2
    return total


def median_time(fn, repeats: int, clock=time.perf_counter) -> float:
    """Median seconds of ``fn()`` over ``repeats`` calls on ``clock`` (wall, or ``time.process_time``)."""
    out = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        out.append(clock() - t0)
    return statistics.median(out)


def trained_model(env: gym.Env, hidden: int, dtype: str = "float32") -> DynamicsModel:
    """A dynamics model of width ``hidden`` predicting in ``dtype``, fitted for one epoch on random observations
    (weights only matter for timing; the same for every dtype)."""
    d, a_dim = int(env.observation_space.shape[0]), int(env.action_space.shape[0])
    cfg = DynamicsConfig(hidden=hidden, epochs=1, predict_dtype=dtype)
    model = DynamicsModel(state_dim=d, action_dim=a_dim, config=cfg, seed=0)
    rng = np.random.default_rng(0)
    s = np.stack([env.observation_space.sample() for _ in range(512)]).astype(np.float32)
    a = rng.uniform(env.action_space.low, env.action_space.high, (512, a_dim)).astype(np.float32)
    model.train(s, a, s + 0.01 * rng.standard_normal(s.shape).astype(np.float32))
    return model


def scoring_ratio(model: DynamicsModel, task, obs0: np.ndarray, cands: np.ndarray, *, loop_model: DynamicsModel,
                  loop_candidates: int, repeats: int) -> dict[str, float]:
    """Candidates per second, batched (one ``sequence_cost`` call on ``model``) vs the one-candidate loop on
    ``loop_model`` (the same weights in float32: the seed's way), wall and CPU. The two are timed in turn within
    each repeat, so both see the same machine load; the ratios are medians of the per-repeat ratios."""
    p, h, _ = cands.shape
    pcfg = PlannerConfig(optimizer="rs", horizon=h, budget=p, population=p)

    def batch() -> None:
        sequence_cost(model, task, obs0, cands, pcfg)

    def loop() -> None:
        for i in range(loop_candidates):
            loop_cost(loop_model, task, obs0, cands[i])

    def timed(fn) -> tuple[float, float]:
        w, c = time.perf_counter(), time.process_time()
        fn()
        return time.perf_counter() - w, time.process_time() - c

    batch(), loop()                                            # warm up
    rates: dict[str, list[float]] = {}
    for _ in range(repeats):
        (bw, bc), (lw, lc) = timed(batch), timed(loop)
        for tag, tb, tl in (("", bw, lw), ("_cpu", bc, lc)):
            rates.setdefault(f"batched_candidates_per{tag}_s", []).append(p / tb)
            rates.setdefault(f"loop_candidates_per{tag}_s", []).append(loop_candidates / tl)
            rates.setdefault(f"batched_over_loop{tag}", []).append((p / tb) / (loop_candidates / tl))
    return {k: statistics.median(v) for k, v in rates.items()}


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="distirl/Qube-v0")
    p.add_argument("--hidden", default="256", help="model widths, comma-separated; the first one is used for actors")
    p.add_argument("--horizon", type=int, default=25)
    p.add_argument("--population", default="500", help="populations, comma-separated; the first one for actors")
    p.add_argument("--dtype", default="float32", help="prediction dtypes, comma-separated; the first one for actors")
    p.add_argument("--threads", type=int, default=1, help="torch threads of this process (both paths)")
    p.add_argument("--budget", type=int, default=500)
    p.add_argument("--loop-candidates", type=int, default=20)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--actors", default="1,2")
    p.add_argument("--address", default="local", help="Ray address for the actors ('local': a new instance)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    env = gym.make(args.env)
    task = make_task(env)
    d, a_dim = int(env.observation_space.shape[0]), int(env.action_space.shape[0])
    hiddens = [int(x) for x in args.hidden.split(",")]
    pops = [int(x) for x in args.population.split(",")]
    rng = np.random.default_rng(0)
    lo, hi = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    obs0, _ = env.reset(seed=0)
    dtypes = args.dtype.split(",")
    res: dict = {"cpu": cpu_info(), "env": args.env, "horizon": args.horizon, "budget": args.budget,
                 "repeats": args.repeats,
                 "threads": args.threads, "scoring": []}
    models = {(hidden, dt): trained_model(env, hidden, dt) for hidden in hiddens for dt in dtypes}
    for (hidden, dt), m in models.items():
        loop_model = models.get((hidden, "float32")) or trained_model(env, hidden)
        for pop in pops:
            row = {"hidden": hidden, "dtype": dt, "path": m.predict_path, "population": pop}
            row.update(scoring_ratio(m, task, obs0, rng.uniform(lo, hi, (pop, args.horizon, a_dim)),
                                     loop_model=loop_model, loop_candidates=args.loop_candidates,
                                     repeats=args.repeats))
            print(json.dumps(row), file=sys.stderr, flush=True)
            res["scoring"].append(row)
    model = models[(hiddens[0], dtypes[0])]
    mcfg = model.config
    cands = rng.uniform(lo, hi, (pops[0], args.horizon, a_dim))
    pcfg = PlannerConfig(optimizer="rs", horizon=args.horizon, budget=args.budget, population=min(pops[0], args.budget))
    local = LocalPlanner(model=model, task=task, config=pcfg, lower=lo, upper=hi)
    res["local_plan_ms"] = 1e3 * median_time(lambda: local.plan(obs0, None, rng), args.repeats)

    print(json.dumps(res), file=sys.stderr, flush=True)         # the in-process figures, in case actors stall
    ks = [int(k) for k in args.actors.split(",") if k]
    if ks:
        from distirl.actors.planner import PlannerPool, start_ray

        start_ray(args.address)
        pools = {}
        for k in ks:
            pools[f"shard{k}"] = PlannerPool(num_planners=k, mode="shard", env=args.env, env_kwargs={},
                                             model_config=mcfg, planner=pcfg, lower=lo, upper=hi, state_dim=d,
                                             action_dim=a_dim, seed=0, cpus=0.25)
        if max(ks) >= 2:
            k = max(ks)
            rcfg = PlannerConfig(optimizer="rs", horizon=args.horizon, budget=args.budget,
                                 population=min(pops[0], args.budget) // k)
            pools[f"restarts{k}"] = PlannerPool(num_planners=k, mode="restarts", env=args.env, env_kwargs={},
                                                model_config=mcfg, planner=rcfg, lower=lo, upper=hi, state_dim=d,
                                                action_dim=a_dim, seed=0, cpus=0.25)
        try:
            for pool in pools.values():
                pool.set_weights(model.get_weights(), model.version)
                pool.plan(obs0, None, rng)                        # warm up the actors
            # interleaved: every repeat times each path once, so all see the same machine load
            times: dict[str, list[float]] = {}

            def timed(key, fn):
                t0 = time.perf_counter()
                fn()
                times.setdefault(key, []).append(time.perf_counter() - t0)

            for _ in range(args.repeats):
                timed("local_score", lambda: sequence_cost(model, task, obs0, cands, pcfg))
                timed("local_plan", lambda: local.plan(obs0, None, rng))
                for name, pool in pools.items():
                    if name.startswith("shard"):
                        timed(f"{name}_score", lambda: pool.score(obs0, cands))
                    timed(f"{name}_plan", lambda: pool.plan(obs0, None, rng))
            med = {k: statistics.median(v) for k, v in times.items()}
            res["paired_local_candidates_per_s"] = pops[0] / med["local_score"]
            res["paired_local_plan_ms"] = 1e3 * med["local_plan"]
            for name in pools:
                if name.startswith("shard"):
                    res[f"{name}_candidates_per_s"] = pops[0] / med[f"{name}_score"]
                    res[f"{name}_over_local"] = med["local_score"] / med[f"{name}_score"]
                res[f"{name}_plan_ms"] = 1e3 * med[f"{name}_plan"]
                res[f"{name}_plan_over_local"] = med[f"{name}_plan"] / med["local_plan"]
        finally:
            for pool in pools.values():
                pool.close()
    print(json.dumps(res))
    return res


if __name__ == "__main__":
    main()
