"""IRL benchmarks.

``python -m bench.irl speed``: one finite-horizon MaxEnt iteration (backward + forward pass)
on a 32x32 gridworld, 4 actions, horizon 100, vectorised (sparse numpy) against the plain-loop
reference of the same pass; median of several runs and the ratio, as JSON on the last line.

``python -m bench.irl evd [--out runs] [--seeds 3]``: EVD and reward correlation against
the number of demonstrations (1, 4, 16, 64, 256) for MaxEnt, deep MaxEnt and MMP on gridworlds and
objectworlds of 8x8 to 32x32, through the ordinary ``launch.py`` job path; each run folder gets
``evd.png`` and ``evd_table.csv``; a markdown table and a JSON line are printed.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Sequence

import numpy as np

from distirl.envs.gridworld import GridworldSpec, gridworld
from distirl.irl.maxent import maxent_pass
from distirl.irl.maxent_reference import maxent_pass_loops

DEMO_COUNTS = (1, 4, 16, 64, 256)

#: (run name, config file, overrides)
EVD_RUNS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("evd_maxent_grid8", "configs/irl_maxent_gridworld.yaml", ("env.size=8", "env.horizon=16")),
    ("evd_maxent_grid16", "configs/irl_maxent_gridworld.yaml", ()),
    ("evd_maxent_grid32", "configs/irl_maxent_gridworld.yaml", ("env.size=32", "env.horizon=64")),
    ("evd_deep_maxent_grid16", "configs/irl_deep_maxent_objectworld.yaml",
     ("env.kind=gridworld", "env.features=onehot", "deep.reward_l2=1.0", "deep.hidden=[64,64]")),
    ("evd_mmp_grid16", "configs/irl_mmp_gridworld.yaml", ()),
    ("evd_maxent_obj16", "configs/irl_maxent_gridworld.yaml",
     ("env.kind=objectworld", "env.features=continuous", "maxent.l2=0.0")),
    ("evd_deep_maxent_obj16", "configs/irl_deep_maxent_objectworld.yaml", ()),
    ("evd_deep_maxent_obj32", "configs/irl_deep_maxent_objectworld.yaml",
     ("env.size=32", "env.horizon=64", "env.n_objects=100")),
)


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def speed(size: int = 32, horizon: int = 100, repeats_fast: int = 15, repeats_loop: int = 3) -> dict:
    """Median seconds of one vectorised and one plain-loop MaxEnt pass, and their ratio."""
    mdp = gridworld(GridworldSpec(size=size, slip=0.3, horizon=horizon))
    r = np.random.default_rng(0).normal(size=mdp.n_states)
    succ, r_list, p0 = mdp.successors(), r.tolist(), mdp.p0.tolist()
    D, V, _ = maxent_pass(mdp, r)  # also builds the sparse matrix once
    D_ref, V_ref = maxent_pass_loops(succ, r_list, p0, horizon)
    err = float(max(np.abs(D - D_ref).max(), np.abs(V - V_ref).max()))
    fast = _median_time(lambda: maxent_pass(mdp, r), repeats_fast)
    loop = _median_time(lambda: maxent_pass_loops(succ, r_list, p0, horizon), repeats_loop)
    return {"bench": "maxent_pass", "grid": f"{size}x{size}", "actions": mdp.n_actions, "horizon": horizon,
            "vectorised_s": fast, "loop_s": loop, "ratio": loop / fast, "max_abs_diff": err,
            "repeats": [repeats_fast, repeats_loop], "target_ratio": 50}


def evd(out: str, seeds: int, names: Sequence[str] = ()) -> dict:
    """Run the EVD curve of every entry of ``EVD_RUNS`` (or those named) and collect the tables."""
    from distirl.jobs import JobContext
    from distirl.jobs.training import run_training

    counts = "[" + ",".join(str(c) for c in DEMO_COUNTS) + "]"
    results = {}
    for name, config, overrides in EVD_RUNS:
        if names and name not in names:
            continue
        sets = [f"run.name={name}", f"curve.demo_counts={counts}", f"curve.seeds={seeds}", *overrides]
        t = time.perf_counter()
        folder = run_training(config, sets, out=out, ctx=JobContext(progress=False))
        summary = json.loads((folder / "summary.json").read_text())
        results[name] = {"folder": str(folder), "wall_s": time.perf_counter() - t, "curve": summary["curve"]}
    return results


def markdown_table(results: dict) -> str:
    """One row per run: relative EVD (and correlation) at each demonstration count."""
    head = "| run | " + " | ".join(f"{c} demos" for c in DEMO_COUNTS) + " |"
    lines = [head, "|" + "---|" * (len(DEMO_COUNTS) + 1)]
    for name, res in results.items():
        by_n = {row["n_demos"]: row for row in res["curve"]}
        cells = [f"{100 * by_n[c]['evd_relative']:.2f}% (r={by_n[c]['reward_correlation']:.2f})"
                 if c in by_n else "-" for c in DEMO_COUNTS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line of the IRL benchmarks."""
    p = argparse.ArgumentParser(prog="python -m bench.irl")
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("speed")
    s.add_argument("--size", type=int, default=32)
    s.add_argument("--horizon", type=int, default=100)
    e = sub.add_parser("evd")
    e.add_argument("--out", default="runs")
    e.add_argument("--seeds", type=int, default=3)
    e.add_argument("--only", nargs="*", default=[])
    args = p.parse_args(argv)
    if args.cmd == "speed":
        print(json.dumps(speed(args.size, args.horizon)))
    else:
        import torch

        torch.set_num_threads(1)
        results = evd(args.out, args.seeds, args.only)
        print(markdown_table(results))
        print(json.dumps(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
