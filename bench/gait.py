"""Forward speed of an imitation run's policy against its demonstrations, on MuJoCo locomotion tasks.

A locomotion return is mostly speed (Hopper-v5: forward velocity + 1 per step alive - a small control cost), so a
score short of the expert's comes either from falling or from a slower gait. For each checkpoint this runs the
deterministic policy on the run's own evaluation episodes (seeds ``run.seed + eval.seed_offset + i``, as training
evaluates) and reports return, length and the torso's mean forward velocity, beside the same velocity in the
demonstrations the run learned from. The velocity is read from the observation on both sides (gymnasium's v5
Hopper, Walker2d and HalfCheetah observe the positions without x, then the velocities, so the torso's x velocity is
column ``nq - 1``).

    python -m bench.gait runs/dac-hopper/checkpoints/best.pt [CHECKPOINT ...] [--episodes 10]
        [--velocity-shifts 0 0.5]

``--velocity-shifts`` also reports the run's learned reward on those steps with the torso's velocity moved by each
shift, all else kept: whether the reward the policy climbs pays for speed.

The last line printed is one JSON object.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from distirl.config import ConfigError
from distirl.data.demos import Transitions
from distirl.envs.make import as_float32, make_env
from distirl.jobs.imitation import checkpoint_policy, load_job_demos, reward_learner_factory
from distirl.nets.checkpoint import load_checkpoint
from distirl.rl.evaluation import play_episodes

FORWARD_TASKS = ("Hopper", "Walker2d", "HalfCheetah")
"""Env families whose observation holds the torso's x velocity at column ``nq - 1``."""


def forward_velocity_column(env: Any, env_id: str) -> int:
    """The observation column of the torso's x velocity; ConfigError for an env it does not know."""
    if not env_id.startswith(FORWARD_TASKS) or not getattr(env.unwrapped, "_exclude_current_positions_from_observation",
                                                           False):
        raise ConfigError(f"env '{env_id}': forward velocity is read only for {', '.join(FORWARD_TASKS)} "
                          "observing positions without x")
    return int(env.unwrapped.model.nq) - 1


def episode_rows(policy: Any, env: Any, column: int, *, episodes: int, first_seed: int,
                 steps: list[tuple[np.ndarray, np.ndarray, np.ndarray, bool]] | None = None) -> list[dict[str, float]]:
    """Return, length and mean forward velocity of the deterministic episodes that training's evaluation plays
    (:func:`~distirl.rl.evaluation.play_episodes`), episode i seeded ``first_seed + i``; each step's ``(obs, action,
    next_obs, terminated)`` is appended to ``steps`` when given."""
    seen: list[tuple[np.ndarray, np.ndarray, np.ndarray, bool]] = [] if steps is None else steps
    start = len(seen)
    played = play_episodes(policy, env, episodes=episodes, first_seed=first_seed,
                           observe=lambda *step: seen.append(step))
    speeds = [float(obs[column]) for obs, *_ in seen[start:]]
    ends = np.cumsum([n for _, n in played])
    return [{"return": r, "length": n, "forward_velocity": float(np.mean(speeds[end - n:end]))}
            for (r, n), end in zip(played, ends)]


def reward_by_velocity_shift(reward_learner: Any, batch: Transitions, column: int,
                             shifts: list[float]) -> dict[str, float]:
    """The reward learner's mean reward on ``batch`` with the torso's x velocity (observation column ``column``,
    in ``obs`` and ``next_obs``) moved by each of ``shifts`` m/s: how much the learned reward pays for speed on the
    same states."""
    out = {}
    for dv in shifts:
        obs, next_obs = batch.obs.copy(), batch.next_obs.copy()
        obs[:, column] += dv
        next_obs[:, column] += dv
        out[f"{dv:+g}"] = float(np.mean(reward_learner.reward(obs, batch.actions, next_obs, batch.done)))
    return out


def gait(checkpoint: str | Path, episodes: int = 10, shifts: list[float] | None = None) -> dict[str, Any]:
    """The policy's episodes and the demonstrations' forward velocity for one checkpoint of a run folder
    (``runs/<name>/checkpoints/<file>.pt``, whose config.yaml is read); with ``shifts``, also the run's learned
    reward on the policy's steps with the velocity moved by each shift (:func:`reward_by_velocity_shift`)."""
    cfg, policy = checkpoint_policy(checkpoint)
    if not hasattr(cfg, "imitation"):
        raise ConfigError(f"{checkpoint}: job '{cfg.job}' learns from no demonstrations")
    env = make_env(cfg.env)
    steps: list[tuple[np.ndarray, np.ndarray, np.ndarray, bool]] = []
    try:
        column = forward_velocity_column(env, cfg.env.id)
        rows = episode_rows(policy, env, column, episodes=episodes, first_seed=cfg.run.seed + cfg.eval.seed_offset,
                            steps=steps)
    finally:
        env.close()
    demos = load_job_demos(cfg.env, cfg.imitation)
    expert_velocity = float(demos.transitions().obs[:, column].mean())    # per step, as for the policy
    policy_velocity = float(np.average([r["forward_velocity"] for r in rows], weights=[r["length"] for r in rows]))
    out = {"checkpoint": str(checkpoint), "env_id": cfg.env.id,
           "mean_return": float(np.mean([r["return"] for r in rows])),
           "lengths": [r["length"] for r in rows], "forward_velocity": policy_velocity,
           "expert_return": float(demos.returns().mean()), "expert_forward_velocity": expert_velocity,
           "velocity_ratio": policy_velocity / expert_velocity, "episodes": rows}
    if shifts:
        expert = demos.transitions(cfg.imitation.subsample, cfg.run.seed)      # the rows the run learned from
        reward_learner = checkpoint_reward_learner(checkpoint, cfg, expert)
        obs, actions, next_obs, done = (np.asarray(x) for x in zip(*steps))
        played = Transitions(obs=as_float32(obs), actions=as_float32(actions), next_obs=as_float32(next_obs),
                             done=done.astype(bool))
        out["reward_by_velocity_shift"] = reward_by_velocity_shift(reward_learner, played, column, shifts)
        out["expert_reward"] = float(np.mean(reward_learner.reward(expert.obs, expert.actions, expert.next_obs,
                                                                   expert.done)))
    return out


def checkpoint_reward_learner(checkpoint: str | Path, cfg: Any, expert: Transitions) -> Any:
    """The run's reward learner (its config's, on ``expert``) with the state saved in ``checkpoint``."""
    state = load_checkpoint(Path(checkpoint).read_bytes(), str(checkpoint)).get("reward_learner")
    if not state:
        raise ConfigError(f"{checkpoint}: the checkpoint holds no reward learner")
    reward_learner = reward_learner_factory(cfg, expert)()
    reward_learner.load_state(state)
    return reward_learner


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--velocity-shifts", type=float, nargs="*", default=[], metavar="DV",
                   help="also the run's learned reward on the policy's steps with the velocity moved by DV m/s")
    a = p.parse_args()
    out = [gait(c, a.episodes, a.velocity_shifts) for c in a.checkpoints]
    for g in out:
        print(f"{g['checkpoint']}: return {g['mean_return']:,.0f}, lengths "
              f"{min(g['lengths'])}-{max(g['lengths'])}, forward velocity {g['forward_velocity']:.3f} m/s against "
              f"the demonstrations' {g['expert_forward_velocity']:.3f} ({g['velocity_ratio']:.1%}; expert return "
              f"{g['expert_return']:,.0f})")
        if "reward_by_velocity_shift" in g:
            shifted = ", ".join(f"{dv} m/s: {r:.3f}" for dv, r in g["reward_by_velocity_shift"].items())
            print(f"  learned reward per step on its steps, velocity moved by {shifted}; on the demonstrations "
                  f"{g['expert_reward']:.3f}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
