"""Seconds per learner update of this tree against an earlier revision, interleaved on one machine.

``python -m bench.update_speed [--baseline 112c4b6] [--variant ppo+gail] [--rounds 9]``

The baseline revision is checked out into a temporary git worktree. One child process per tree (one torch
thread each, its own ``distirl`` first on ``sys.path``) builds the learner of ``bench.imitation_cost`` for the
variant (the shipped Hopper settings: batch 4,096, PPO 10 epochs of minibatch 128, GAIL 2 and VAIL 3 discriminator
passes of minibatch 512, 25 expert trajectories) on one fixed fragment, makes one warm-up update, then one timed
update per order from this process. Orders alternate between the two children round by round (the first one
swaps every round), so both see the same machine load; the figure is the median over rounds of each round's ratio
baseline / this tree. The last line printed is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from distirl.hardware import cpu_info

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import sys, time, torch
torch.set_num_threads(1)
import distirl
from bench.imitation_cost import build
from distirl.data.demos import load_demos
from distirl.envs.make import EnvConfig
from distirl.nets.policy import PolicyConfig
from distirl.rl.rollout import RolloutConfig, Sampler
env, policy = EnvConfig(id="Hopper-v5", num_envs=8), PolicyConfig(hidden=(64, 64))
expert = load_demos("data/demos/hopper-v5.npz").transitions()
sampler = Sampler(env=env, policy=policy, rollout=RolloutConfig(fragment_length=512), actor_id=0, seed=0)
fragment = sampler.sample()
sampler.close()
learner = build(sys.argv[1], env, policy, expert)
learner.add(fragment)
learner.update()
print("ready", distirl.__file__, flush=True)
for line in sys.stdin:
    learner.add(fragment)
    t0 = time.perf_counter()
    learner.update()
    print(time.perf_counter() - t0, flush=True)
"""


def _child(root: Path, variant: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(root), OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-c", CHILD, variant], cwd=root, env=env, text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    ready = proc.stdout.readline().split()
    if not ready or ready[0] != "ready" or not Path(ready[1]).resolve().is_relative_to(root.resolve()):
        proc.kill()
        raise RuntimeError(f"the learner process for {root} did not start (or imported distirl from elsewhere: "
                           f"{ready})")
    return proc


def _time(proc: subprocess.Popen) -> float:
    proc.stdin.write("update\n")
    proc.stdin.flush()
    return float(proc.stdout.readline())


def measure(baseline: Path, variant: str, rounds: int) -> dict[str, list[float]]:
    """Seconds per update of each tree, ``rounds`` interleaved updates each."""
    procs = {"baseline": _child(baseline, variant), "this": _child(ROOT, variant)}
    times: dict[str, list[float]] = {k: [] for k in procs}
    try:
        for r in range(rounds):
            for name in (("baseline", "this") if r % 2 == 0 else ("this", "baseline")):
                times[name].append(_time(procs[name]))
    finally:
        for p in procs.values():
            p.stdin.close()
            p.wait(timeout=60)
    return times


def main(argv: list[str] | None = None) -> dict:
    """Check out the baseline, time both trees, print the medians and the ratio as JSON."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", default="112c4b6", help="git revision to compare with")
    p.add_argument("--variant", action="append", help="ppo, ppo+gail, ppo+vail, ... (repeatable; default ppo+gail)")
    p.add_argument("--rounds", type=int, default=9)
    args = p.parse_args(argv)
    rev = subprocess.run(["git", "rev-parse", "--short", args.baseline], cwd=ROOT, check=True, text=True,
                         capture_output=True).stdout.strip()
    out: dict = {"baseline": rev, "cpu": cpu_info(), "rounds": args.rounds, "variants": {}}
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "baseline"
        subprocess.run(["git", "worktree", "add", "--detach", str(tree), rev], cwd=ROOT, check=True,
                       capture_output=True)
        try:
            for variant in args.variant or ["ppo+gail"]:
                t = measure(tree, variant, args.rounds)
                ratios = [b / a for b, a in zip(t["baseline"], t["this"])]
                out["variants"][variant] = {
                    "baseline_s": round(statistics.median(t["baseline"]), 3),
                    "this_s": round(statistics.median(t["this"]), 3),
                    "speedup": round(statistics.median(ratios), 2),
                    "speedup_range": [round(min(ratios), 2), round(max(ratios), 2)]}
                print(variant, out["variants"][variant], flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, capture_output=True)
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
