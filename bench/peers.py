"""PPO end to end against the libraries a user would pick instead, at equal settings, in one run.

``python -m bench.peers``: ours (2 Ray rollout workers), Stable-Baselines3 PPO (2 envs,
DummyVecEnv; the optional ``bench`` extra) and RLlib PPO (new API stack, 2 env runners; run from
``.venv-rllib``, see ``make bench-peers``). Settings for all: train batch 4096, minibatch 256,
10 epochs, 64x64 tanh actor and critic, lr 3e-4, gamma 0.99, lambda 0.95, Hopper-v5. Each repeat
runs the three in turn; the last line is one JSON object with medians and ratios.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import time
from pathlib import Path
from typing import Any

from bench.throughput import CONFIG, ppo_end_to_end
from distirl.config import REPO_ROOT
from distirl.jobs.training import resolve_config

RLLIB_PYTHON = REPO_ROOT / ".venv-rllib" / "bin" / "python"


def sb3_ppo(env_id: str, steps: int) -> float:
    """Env steps/s of Stable-Baselines3 PPO learning for ``steps`` (construction excluded)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    env = make_vec_env(env_id, n_envs=2, seed=0)
    model = PPO("MlpPolicy", env, n_steps=2048, batch_size=256, n_epochs=10, learning_rate=3e-4, gamma=0.99,
                gae_lambda=0.95, clip_range=0.2, device="cpu", seed=0, verbose=0,
                policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=torch.nn.Tanh))
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t0
    env.close()
    return model.num_timesteps / wall


def rllib_ppo(iterations: int, python: Path = RLLIB_PYTHON) -> float | None:
    """Env steps/s of RLlib PPO from its own venv; None when that venv is missing."""
    if not python.exists():
        return None
    out = subprocess.run([str(python), str(Path(__file__).with_name("rllib_ppo.py")), "--iterations", str(iterations)],
                         capture_output=True, text=True, timeout=1800, cwd=REPO_ROOT)
    if out.returncode != 0:
        raise RuntimeError(f"RLlib benchmark failed:\n{out.stderr[-3000:]}")
    return float(json.loads(out.stdout.strip().splitlines()[-1])["env_steps_per_s"])


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run ours, SB3 and RLlib ``--repeats`` times each, interleaved; print medians and ratios."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--steps", type=int, default=40960, help="timed env steps per run (10 PPO iterations)")
    args = p.parse_args(argv)
    _, cfg = resolve_config(CONFIG)
    runs: dict[str, list[float]] = {"ours": [], "sb3": [], "rllib": []}
    for _ in range(args.repeats):
        runs["ours"].append(ppo_end_to_end(cfg, 2, args.steps))
        runs["sb3"].append(sb3_ppo(cfg.env.id, args.steps))
        rl = rllib_ppo(max(1, args.steps // 4096))
        if rl is not None:
            runs["rllib"].append(rl)
    out: dict[str, Any] = {f"{k}_env_steps_per_s": statistics.median(v) for k, v in runs.items() if v}
    for peer in ("sb3", "rllib"):
        if runs[peer]:
            out[f"ratio_ours_vs_{peer}"] = statistics.median([a / b for a, b in zip(runs["ours"], runs[peer])])
    out.update(env_id=cfg.env.id, repeats=args.repeats, steps=args.steps, runs=runs)
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
