"""Scale-out on a 3-node ``ray.cluster_utils.Cluster`` built on this machine: a learner group and planner actors.

``python -m bench.cluster_scaling [--learners 1,2] [--budgets 500,2000,8000,16000] [--actors 1,2,3] [--repeats 5]
[--skip-ppo] [--skip-mpc] [--time-limit 1800]``

Starts a head node and two worker nodes (``--node-cpus`` CPUs each, all on loopback) and joins it as the driver.

(A) PPO on Hopper-v5 end to end: ``configs/bench_hopper_ppo_3node.yaml`` (``bench_hopper_ppo.yaml`` for 40
updates, each learner reserving a whole node, so two learners sit on two nodes and their all-reduce crosses nodes;
2 rollout workers of one CPU each) run through the project's training entry
(:func:`distirl.jobs.training.run_training` against the cluster's address) with ``learner.num_learners`` = 1 then
2, back to back. Reports the run's own ``env_steps_per_s`` from its ``summary.json`` and the node each actor ran
on. Run folders go to a temporary directory that is removed afterwards.

(B) MPC plan latency on distirl/BallBalancer-v0 with the planner of ``configs/mpc_ballbalancer_800.yaml`` (CEM,
horizon 30, population 800, 2 x 256 model) at several plan budgets (16,000 is the shipped one): in-process
scoring (:class:`~distirl.planning.mpc.LocalPlanner`, ``--threads`` torch threads) against a
:class:`~distirl.actors.planner.PlannerPool` of K shard actors. Each actor reserves a whole node, so K actors sit
on K different nodes. Every repeat times the in-process plan and the pool's plan in turn (same machine load); the
figures are medians of ``--repeats`` plans after one warm-up plan. The model and timing helpers are
``bench.mpc``'s. Writes ``bench/figures/mpc_planner_scaling.png``.

Everything runs under ``--time-limit``: past it the bench is interrupted (SIGINT) and the cluster shut down.
Progress goes to stderr; the last line of stdout is one JSON object with both parts' figures.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import signal
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
# Keep every address on loopback (as tests/multinode_check.py does).
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import ray  # noqa: E402
import torch  # noqa: E402
from ray.cluster_utils import Cluster  # noqa: E402

import distirl.envs  # noqa: E402,F401
from bench.mpc import median_time, trained_model  # noqa: E402
from distirl.hardware import cpu_info  # noqa: E402
from distirl.jobs import JobContext  # noqa: E402
from distirl.jobs.training import resolve_config, run_training  # noqa: E402
from distirl.planning.mpc import LocalPlanner, PlannerConfig  # noqa: E402
from distirl.planning.tasks import make_task  # noqa: E402

PPO_CONFIG = "configs/bench_hopper_ppo_3node.yaml"
MPC_CONFIG = "configs/mpc_ballbalancer_800.yaml"
MPC_ENV = "distirl/BallBalancer-v0"
FIGURE = Path("bench/figures/mpc_planner_scaling.png")


def log(message: str) -> None:
    """A progress line on stderr."""
    print(f"[cluster_scaling {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def start_cluster(num_nodes: int, node_cpus: int) -> Cluster:
    """A head node and ``num_nodes - 1`` worker nodes on loopback, ``node_cpus`` CPUs each, with the driver
    joined to it."""
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": node_cpus, "node_ip_address": "127.0.0.1",
                                                           "include_dashboard": False})
    for _ in range(num_nodes - 1):
        cluster.add_node(num_cpus=node_cpus, node_ip_address="127.0.0.1")
    cluster.wait_for_nodes()
    ray.init(address=cluster.address, log_to_driver=False)
    return cluster


def node_index() -> dict[str, int]:
    """Node id -> 0 for the head node, then 1, 2... in the order Ray lists the others."""
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    head = [n for n in nodes if n.get("Resources", {}).get("node:__internal_head__")]
    rest = [n for n in nodes if n not in head]
    return {n["NodeID"]: i for i, n in enumerate(head + rest)}


def actor_nodes(classes: tuple[str, ...], before: set[str]) -> dict[str, list[int]]:
    """For each class in ``classes``: the node index of every actor of it created since the snapshot ``before``
    (actor ids). Empty when Ray's actor table cannot be read."""
    try:
        from ray._private.state import actors as actor_table

        table = actor_table()
    except Exception:  # noqa: BLE001  (a developer API that moved)
        return {}
    index = node_index()
    out: dict[str, list[int]] = {c: [] for c in classes}
    for actor_id, info in table.items():
        name = info.get("ActorClassName", "")
        if actor_id in before or name not in classes:
            continue
        out[name].append(index.get(info.get("Address", {}).get("NodeID", ""), -1))
    return {k: sorted(v) for k, v in out.items()}


def actor_ids() -> set[str]:
    """Ids of every actor Ray's actor table holds now (empty when it cannot be read)."""
    try:
        from ray._private.state import actors as actor_table

        return set(actor_table())
    except Exception:  # noqa: BLE001
        return set()


def run_ppo(num_learners: int, *, out: Path, address: str) -> dict[str, Any]:
    """One training run of :data:`PPO_CONFIG` with ``num_learners`` learners; its summary figures."""
    overrides = [f"learner.num_learners={num_learners}"]
    before = actor_ids()
    t0 = time.perf_counter()
    path = run_training(PPO_CONFIG, overrides, out=out, ctx=JobContext(address=address, progress=False))
    wall = time.perf_counter() - t0
    summary = json.loads((Path(path) / "summary.json").read_text())
    keys = ("status", "env_steps", "env_steps_per_s", "train_wall_s", "updates", "policy_version", "eval_return",
            "restarts", "learner_restarts", "dropped_stale", "credit_grants")
    row = {"num_learners": num_learners, **{k: summary.get(k) for k in keys}, "job_wall_s": round(wall, 1),
           "nodes": actor_nodes(("LearnerWorker", "RolloutWorker", "EvaluationWorker"), before),
           "overrides": overrides}
    log(f"PPO N={num_learners}: {row['env_steps_per_s']} env steps/s over {row['env_steps']} steps "
        f"({row['status']}), nodes {row['nodes']}")
    return row


def part_ppo(args: argparse.Namespace, address: str) -> dict[str, Any]:
    """(A): the learner-group runs, back to back, in a temporary folder."""
    runs = []
    with tempfile.TemporaryDirectory(prefix="cluster_scaling_") as tmp:
        for n in [int(x) for x in args.learners.split(",") if x]:
            runs.append(run_ppo(n, out=Path(tmp), address=address))
    rate = {r["num_learners"]: r["env_steps_per_s"] for r in runs}
    ratio = rate[2] / rate[1] if rate.get(1) and rate.get(2) else None
    return {"config": PPO_CONFIG, "runs": runs, "n2_over_n1": ratio}


def planner_config(budget: int) -> tuple[PlannerConfig, Any]:
    """The planner of :data:`MPC_CONFIG` at ``budget`` sequences per plan (population capped at the budget), and
    that config's model section."""
    _, cfg = resolve_config(MPC_CONFIG)
    pcfg = dataclasses.replace(cfg.planner, budget=budget, population=min(cfg.planner.population, budget))
    return pcfg, cfg.model


def time_pool(k: int, budget: int, *, model: Any, local: LocalPlanner, env: gym.Env, obs0: np.ndarray,
              cpus: float, repeats: int) -> dict[str, Any]:
    """Plan latency of a K-actor shard pool against ``local``, timed in turn within each repeat."""
    from distirl.actors.planner import PlannerPool

    lo, hi = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    d, a_dim = int(env.observation_space.shape[0]), int(env.action_space.shape[0])
    before = actor_ids()
    t0 = time.perf_counter()
    pool = PlannerPool(num_planners=k, mode="shard", env=MPC_ENV, env_kwargs={}, model_config=model.config,
                       planner=local.config, lower=lo, upper=hi, state_dim=d, action_dim=a_dim, seed=0, cpus=cpus)
    try:
        pool.set_weights(model.get_weights(), model.version)
        start_s = time.perf_counter() - t0
        rng = np.random.default_rng(0)
        pool.plan(obs0, None, rng)                           # warm up
        local_s, pool_s = [], []
        for _ in range(repeats):
            local_s.append(median_time(lambda: local.plan(obs0, None, rng), 1))
            pool_s.append(median_time(lambda: pool.plan(obs0, None, rng), 1))
        nodes = actor_nodes(("PlannerWorker",), before).get("PlannerWorker", [])
    finally:
        pool.close()
    ratio = statistics.median(p / q for p, q in zip(pool_s, local_s))
    return {"plan_ms": 1e3 * statistics.median(pool_s), "paired_in_process_ms": 1e3 * statistics.median(local_s),
            "over_in_process": ratio, "sequences_per_s": budget / statistics.median(pool_s), "nodes": nodes,
            "start_s": round(start_s, 2), "local_samples_s": local_s}


def part_mpc(args: argparse.Namespace) -> dict[str, Any]:
    """(B): in-process against K planner actors at each budget."""
    torch.set_num_threads(args.threads)
    env = gym.make(MPC_ENV)
    obs0, _ = env.reset(seed=0)
    budgets = [int(b) for b in args.budgets.split(",")]
    shipped, mcfg = planner_config(max(budgets))
    model = trained_model(env, mcfg.hidden, mcfg.predict_dtype)
    task = make_task(env)
    lo, hi = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    ks = [int(k) for k in args.actors.split(",") if k]
    rows = []
    for budget in budgets:
        pcfg, _ = planner_config(budget)
        local = LocalPlanner(model=model, task=task, config=pcfg, lower=lo, upper=hi)
        local.plan(obs0, None, np.random.default_rng(0))       # warm up
        row: dict[str, Any] = {"budget": budget, "population": pcfg.population, "actors": {}}
        samples: list[float] = []
        for k in ks:
            try:
                res = time_pool(k, budget, model=model, local=local, env=env, obs0=obs0, cpus=args.node_cpus,
                                repeats=args.repeats)
            except Exception as exc:  # noqa: BLE001  (a pool that could not be placed or failed: say so, go on)
                log(f"budget {budget}, K={k}: {type(exc).__name__}: {exc}")
                row["actors"][k] = {"error": f"{type(exc).__name__}: {exc}"[:500]}
                continue
            samples += res.pop("local_samples_s")
            row["actors"][k] = res
            log(f"budget {budget}: K={k} {res['plan_ms']:.1f} ms vs in-process {res['paired_in_process_ms']:.1f} ms "
                f"(x{res['over_in_process']:.2f}), actors on nodes {res['nodes']}")
        if not samples:
            samples = [median_time(lambda: local.plan(obs0, None, np.random.default_rng(0)), 1)
                       for _ in range(args.repeats)]
        row["in_process_ms"] = 1e3 * statistics.median(samples)
        row["in_process_sequences_per_s"] = budget / statistics.median(samples)
        row["in_process_plans_timed"] = len(samples)
        rows.append(row)
    wins = {k: next((r["budget"] for r in rows if r["actors"].get(k, {}).get("over_in_process", 9e9) < 1.0), None)
            for k in ks}
    return {"config": MPC_CONFIG, "env": MPC_ENV, "optimizer": shipped.optimizer,
            "horizon": shipped.horizon, "hidden": model.config.hidden, "layers": model.config.layers,
            "predict_path": model.predict_path,
            "note": "model built by bench.mpc.trained_model: history 0 (the config's model has history 1, a "
                    "20- instead of 10-wide input); predict_dtype bfloat16 falls back to float32 without native "
                    "bfloat16", "threads": args.threads, "mode": "shard", "actor_cpus": args.node_cpus,
            "repeats": args.repeats, "rows": rows, "first_budget_where_k_beats_in_process": wins}


def plot(mpc: dict[str, Any], path: Path) -> None:
    """Plan latency against budget for in-process scoring and each K."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = mpc["rows"]
    budgets = [r["budget"] for r in rows]
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.plot(budgets, [r["in_process_ms"] for r in rows], "o-", color="black",
            label=f"in-process ({mpc['threads']} torch thread{'s' if mpc['threads'] > 1 else ''})")
    ks = sorted({k for r in rows for k in r["actors"]})
    for k in ks:
        pts = [(r["budget"], r["actors"][k]["plan_ms"]) for r in rows if "plan_ms" in r["actors"].get(k, {})]
        if pts:
            ax.plot(*zip(*pts), "s--", label=f"K = {k} planner actor{'s' if k > 1 else ''} (shard)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("plan budget (sequences scored per plan)")
    ax.set_ylabel("plan latency, ms (median)")
    cpu = str(cpu_info()["model"])
    ax.set_title(f"BallBalancer CEM plan, H={mpc['horizon']}, 2x{mpc['hidden']} model\n"
                 f"3-node Ray cluster on one {cpu[:40]}", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def watchdog(limit_s: float, cluster_ref: list[Cluster]) -> threading.Timer:
    """After ``limit_s``: SIGINT to this process (the main thread unwinds and shuts the cluster down); 90 s later,
    if it is still here, shut the cluster down from this thread and exit."""
    def hard_stop() -> None:
        log("still running 90 s after the interrupt: shutting the cluster down and exiting")
        for cluster in cluster_ref:
            cluster.shutdown()
        os._exit(124)

    def fire() -> None:
        log(f"time limit of {limit_s:.0f} s reached: interrupting")
        later = threading.Timer(90.0, hard_stop)
        later.daemon = True
        later.start()
        os.kill(os.getpid(), signal.SIGINT)

    timer = threading.Timer(limit_s, fire)
    timer.daemon = True
    timer.start()
    return timer


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--nodes", type=int, default=3, help="Ray nodes: the head and nodes - 1 workers")
    p.add_argument("--node-cpus", type=int, default=2, help="CPUs each node advertises")
    p.add_argument("--learners", default="1,2", help="learner.num_learners values, in order")
    p.add_argument("--budgets", default="500,2000,8000,16000", help="plan budgets, comma-separated")
    p.add_argument("--actors", default="1,2,3", help="K planner actors, comma-separated")
    p.add_argument("--threads", type=int, default=1, help="torch threads of in-process scoring")
    p.add_argument("--repeats", type=int, default=5, help="timed plans per point")
    p.add_argument("--skip-ppo", action="store_true")
    p.add_argument("--skip-mpc", action="store_true")
    p.add_argument("--figure", default=str(FIGURE))
    p.add_argument("--time-limit", type=float, default=1800.0, help="seconds before the whole bench is stopped")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    clusters: list[Cluster] = []
    timer = watchdog(args.time_limit, clusters)
    res: dict[str, Any] = {"bench": "cluster_scaling", "cpu": cpu_info(), "os_cpus": os.cpu_count(),
                           "cluster": {"nodes": args.nodes, "cpus_per_node": args.node_cpus,
                                       "addresses": "127.0.0.1 (one machine)"},
                           "settings": {k: v for k, v in vars(args).items()}}
    try:
        clusters.append(start_cluster(args.nodes, args.node_cpus))
        res["cluster"]["ray"] = ray.__version__
        res["cluster"]["alive_nodes"] = len(node_index())
        log(f"cluster up at {clusters[0].address}: {res['cluster']['alive_nodes']} nodes, "
            f"{ray.cluster_resources().get('CPU', 0):g} CPUs")
        if not args.skip_ppo:
            res["ppo"] = part_ppo(args, clusters[0].address)
            print(json.dumps(res), file=sys.stderr, flush=True)     # part A's figures, in case part B stalls
        if not args.skip_mpc:
            res["mpc"] = part_mpc(args)
            plot(res["mpc"], Path(args.figure))
            res["figure"] = args.figure
    finally:
        timer.cancel()
        ray.shutdown()
        for cluster in clusters:
            cluster.shutdown()
    res["wall_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(res))
    return res


if __name__ == "__main__":
    main()
