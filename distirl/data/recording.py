"""Recording demonstrations: episodes of a policy packaged with their metadata, and the random-action return that is
the normalised score's zero."""
from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np

from distirl.data.demo_set import DemoError, DemoSet, from_trajectories


def space_spec(space: gym.Space) -> dict[str, Any]:
    """JSON description of a flat Box or Discrete space."""
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n)}
    if isinstance(space, gym.spaces.Box):
        return {"type": "Box", "shape": [int(s) for s in space.shape]}
    raise DemoError(f"unsupported space {space}")


def rollout_episodes(env: gym.Env, act: Any, episodes: int, seed: int) -> list[dict[str, np.ndarray]]:
    """Run ``episodes`` episodes with ``act(obs) -> action``; per-trajectory dicts for :func:`from_trajectories`."""
    out = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        o, a, r = [np.asarray(obs, np.float32)], [], []
        while True:
            action = act(o[-1])
            obs, rew, term, trunc, _ = env.step(action)
            a.append(np.asarray(action))
            r.append(float(rew))
            o.append(np.asarray(obs, np.float32))
            if term or trunc:
                break
        out.append({"obs": np.stack(o), "actions": np.stack(a), "rewards": np.array(r, np.float32),
                    "terminated": bool(term), "truncated": bool(trunc and not term)})
    return out


def random_return(env: gym.Env, episodes: int = 10, seed: int = 0) -> float:
    """Mean true return of uniformly random actions (the normalised score's zero)."""
    env.action_space.seed(seed)
    trajs = rollout_episodes(env, lambda _: env.action_space.sample(), episodes, seed)
    return float(np.mean([t["rewards"].sum() for t in trajs]))


def normalized_score(ret: float, random: float, expert: float) -> float:
    """(R - R_random) / (R_expert - R_random)."""
    return float((ret - random) / (expert - random)) if expert != random else float("nan")


def record_demos(policy: Any, env: gym.Env, *, env_id: str, episodes: int, seed: int, command: str,
                 deterministic: bool = True) -> DemoSet:
    """Roll out ``policy`` (an ActorCritic or a squashed Gaussian actor) for ``episodes`` episodes and package them
    with metadata."""
    discrete = isinstance(env.action_space, gym.spaces.Discrete)

    def act(o: np.ndarray) -> np.ndarray:
        a, _, _ = policy.act(o[None], deterministic=deterministic)
        a = a[0]
        return a if discrete else np.clip(a, env.action_space.low, env.action_space.high).astype(np.float32)

    trajs = rollout_episodes(env, act, episodes, seed)
    meta = {"env_id": env_id, "observation_space": space_spec(env.observation_space),
            "action_space": space_spec(env.action_space),
            "expert_return": float(np.mean([t["rewards"].sum() for t in trajs])),
            "random_return": random_return(env, 10, seed + 100_000), "command": command,
            "deterministic": deterministic, "created": time.strftime("%Y-%m-%dT%H:%M:%S")}
    return from_trajectories(trajs, meta=meta, source=f"recorded from {env_id}")
