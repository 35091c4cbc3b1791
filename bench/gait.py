"""Forward speed of an imitation run's policy against its demonstrations, on MuJoCo locomotion tasks.

A locomotion return is mostly speed (Hopper-v5: forward velocity + 1 per step alive - a small control cost), so a
score short of the expert's comes either from falling or from a slower gait. For each checkpoint this runs the
deterministic policy on the run's own evaluation episodes (seeds ``run.seed + eval.seed_offset + i``, as training
evaluates) and reports return, length and the torso's mean forward velocity, beside the same velocity in the
demonstrations the run learned from. The velocity is read from the observation on both sides (gymnasium's v5
Hopper, Walker2d and HalfCheetah observe the positions without x, then the velocities, so the torso's x velocity is
column ``nq - 1``).

    python -m bench.gait runs/dac-hopper/checkpoints/best.pt [CHECKPOINT ...] [--episodes 10]

The last line printed is one JSON object.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from distirl.config import ConfigError
from distirl.envs.make import as_float32, make_env, spaces_of
from distirl.jobs.imitation import load_checkpoint_weights, load_job_demos
from distirl.jobs.training import resolve_config
from distirl.nets.checkpoint import load_checkpoint
from distirl.nets.squashed import make_policy
from distirl.rl.offpolicy import policy_kind

FORWARD_TASKS = ("Hopper", "Walker2d", "HalfCheetah")
"""Env families whose observation holds the torso's x velocity at column ``nq - 1``."""


def forward_velocity_column(env: Any, env_id: str) -> int:
    """The observation column of the torso's x velocity; ConfigError for an env it does not know."""
    if not env_id.startswith(FORWARD_TASKS) or not getattr(env.unwrapped, "_exclude_current_positions_from_observation",
                                                           False):
        raise ConfigError(f"env '{env_id}': forward velocity is read only for {', '.join(FORWARD_TASKS)} "
                          "observing positions without x")
    return int(env.unwrapped.model.nq) - 1


def episode_rows(policy: Any, env: Any, column: int, *, episodes: int, first_seed: int) -> list[dict[str, float]]:
    """Return, length and mean forward velocity of ``episodes`` deterministic episodes, episode i seeded
    ``first_seed + i``."""
    rows = []
    for i in range(episodes):
        obs, _ = env.reset(seed=first_seed + i)
        total, speeds, done = 0.0, [], False
        while not done:
            speeds.append(float(obs[column]))
            a, _, _ = policy.act(as_float32(obs)[None], deterministic=True)
            obs, r, term, trunc, _ = env.step(np.clip(a[0], env.action_space.low, env.action_space.high))
            total += float(r)
            done = term or trunc
        rows.append({"return": total, "length": len(speeds), "forward_velocity": float(np.mean(speeds))})
    return rows


def gait(checkpoint: str | Path, episodes: int = 10) -> dict[str, Any]:
    """The policy's episodes and the demonstrations' forward velocity for one checkpoint of a run folder
    (``runs/<name>/checkpoints/<file>.pt``, whose config.yaml is read)."""
    ckpt = Path(checkpoint)
    config_path = ckpt.parent.parent / "config.yaml"
    if not config_path.is_file():
        raise ConfigError(f"{ckpt}: no config.yaml at {config_path} (expected runs/<name>/checkpoints/)")
    _, cfg = resolve_config(config_path)
    if not hasattr(cfg, "imitation"):
        raise ConfigError(f"{config_path}: job '{cfg.job}' learns from no demonstrations")
    kind = policy_kind(cfg.learner.algorithm)
    policy = make_policy(*spaces_of(cfg.env), cfg.policy, kind)
    policy.set_weights(load_checkpoint_weights(str(ckpt), cfg.env, cfg.policy, kind))
    env_steps = int(load_checkpoint(ckpt.read_bytes(), str(ckpt)).get("env_steps", 0))
    env = make_env(cfg.env)
    try:
        column = forward_velocity_column(env, cfg.env.id)
        rows = episode_rows(policy, env, column, episodes=episodes, first_seed=cfg.run.seed + cfg.eval.seed_offset)
    finally:
        env.close()
    demos = load_job_demos(cfg.env, cfg.imitation)
    expert_velocity = float(demos.transitions().obs[:, column].mean())    # per step, as for the policy
    policy_velocity = float(np.average([r["forward_velocity"] for r in rows], weights=[r["length"] for r in rows]))
    return {"checkpoint": str(ckpt), "env_id": cfg.env.id, "env_steps": env_steps,
            "mean_return": float(np.mean([r["return"] for r in rows])),
            "lengths": [r["length"] for r in rows], "forward_velocity": policy_velocity,
            "expert_return": float(demos.returns().mean()), "expert_forward_velocity": expert_velocity,
            "velocity_ratio": policy_velocity / expert_velocity, "episodes": rows}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--episodes", type=int, default=10)
    a = p.parse_args()
    out = [gait(c, a.episodes) for c in a.checkpoints]
    for g in out:
        print(f"{g['checkpoint']} ({g['env_steps']:,} env steps): return {g['mean_return']:,.0f}, lengths "
              f"{min(g['lengths'])}-{max(g['lengths'])}, forward velocity {g['forward_velocity']:.3f} m/s against "
              f"the demonstrations' {g['expert_forward_velocity']:.3f} ({g['velocity_ratio']:.1%}; expert return "
              f"{g['expert_return']:,.0f})")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
