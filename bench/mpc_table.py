"""The MPC comparison table of BENCHMARKS.md from mpc run folders: per env and optimiser, the median over seeds of
the 10-episode mean return (and each seed's), planning ms per decision, candidates per second, training env steps.

``python -m bench.mpc_table runs/t6_*``  (folders whose summary.json comes from ``job: mpc``)
"""
from __future__ import annotations

import argparse
import json
import statistics
from collections import defaultdict
from pathlib import Path

ORDER = ("rs", "sa", "abc", "cem")


def load(folders: list[str]) -> dict[tuple[str, str], list[dict]]:
    """Summaries grouped by (env id, optimiser); folders without an mpc summary are skipped."""
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for f in folders:
        path = Path(f) / "summary.json"
        if not path.is_file():
            continue
        s = json.loads(path.read_text())
        if "optimizer" in s and "eval_return_mean" in s:
            groups[(s["env_id"], s["optimizer"])].append(s)
    return groups


def _fmt(x: float) -> str:
    return f"{x:.2f}" if abs(x) < 100 else f"{x:.1f}"


def table(groups: dict[tuple[str, str], list[dict]]) -> str:
    """Markdown rows, envs in first-seen order and optimisers in ORDER."""
    lines = ["| env | optimiser | seeds | return, median of seeds (each seed: mean of 10 ep.) | terminated ep. | "
             "plan ms / decision | candidates / s | train env steps | pole held up (CartpoleSwing) |",
             "|---|---|---|---|---|---|---|---|---|"]
    envs = list(dict.fromkeys(e for e, _ in groups))
    for env in envs:
        for opt in ORDER:
            runs = groups.get((env, opt))
            if not runs:
                continue
            rets = [r["eval_return_mean"] for r in runs]
            med = lambda key: statistics.median(r[key] for r in runs)   # noqa: E731
            each = ", ".join(_fmt(x) for x in rets)
            episodes = sum(len(r["eval_returns"]) for r in runs)
            held = (f"{sum(r['cartpole_held_upright_episodes'] for r in runs)}/{episodes} ep."
                    if "cartpole_held_upright_episodes" in runs[0] else "")
            lines.append(f"| {env.split('/')[-1]} | {opt} | {len(runs)} | "
                         f"**{_fmt(statistics.median(rets))}** ({each}) | "
                         f"{sum(r['eval_terminated'] for r in runs)}/{episodes} | {med('planning_ms_per_step'):.1f} | "
                         f"{med('candidates_per_s'):,.0f} | {med('env_steps'):,.0f} | {held} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> str:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+")
    out = table(load(p.parse_args(argv).folders))
    print(out)
    return out


if __name__ == "__main__":
    main()
