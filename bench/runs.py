"""Repeat a training command and report medians: ``python -m bench.runs --config X --repeats 3``.

Each repeat is a fresh ``launch.py`` process with ``run.seed`` set to the repeat index (unless
``--same-seed``); the figures are read from each run's summary.json. Last line: one JSON object.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from distirl.config import REPO_ROOT

KEYS = ("eval_return", "env_steps", "train_wall_s", "wall_s", "env_steps_per_s", "restarts", "dropped_messages",
        "best_eval_return", "best_normalized_score", "normalized_score", "steps_to_0.9", "evd_ratio")


def run_once(config: str, overrides: list[str], workers: int | None, out: Path, serial: bool = False) -> dict[str, Any]:
    """One launch.py process; its summary.json plus the wall time of the whole process."""
    cmd = [sys.executable, str(REPO_ROOT / "launch.py"), "--config", config, "--no-progress", "--out", str(out)]
    if workers:
        cmd += ["--workers", str(workers)]
    if serial:
        cmd.append("--serial")
    for o in overrides:
        cmd += ["--set", o]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO_ROOT)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}")
    folder = Path(proc.stdout.strip().splitlines()[-1])
    summary = json.loads((folder / "summary.json").read_text())
    summary["process_wall_s"] = time.perf_counter() - t0
    return summary


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the repeats and print medians of the summary figures."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--config", required=True)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--workers", type=int)
    p.add_argument("--set", dest="overrides", action="append", default=[])
    p.add_argument("--same-seed", action="store_true")
    p.add_argument("--serial", action="store_true", help="run each repeat with launch.py --serial")
    args = p.parse_args(argv)
    summaries = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            seed = [] if args.same_seed else [f"run.seed={i}"]
            summaries.append(run_once(args.config, args.overrides + seed + [f"run.name=r{i}"], args.workers, Path(tmp),
                                      args.serial))
    out: dict[str, Any] = {"config": args.config, "overrides": args.overrides, "repeats": args.repeats}
    for key in (*KEYS, "process_wall_s"):
        vals = [s[key] for s in summaries if isinstance(s.get(key), (int, float))]
        if len(vals) < len(summaries) and key in ("steps_to_0.9",):
            out[key] = [s.get(key) for s in summaries]       # None where a run never got there
        elif vals:
            out[f"median_{key}"] = statistics.median(vals)
            out[key] = vals
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
