"""Stable-Baselines3's SAC at the settings of one of our SAC configs, evaluated by our protocol.

``python -m bench.sac_baseline --config configs/sac_hopper.yaml --seed 0`` trains SB3's SAC with the config's
learning rate, discount, Polyak rate, batch, buffer, warm-up, replay ratio, network widths, temperature and step
budget; every ``learner.train_batch_size * eval.every_updates`` steps it plays the config's evaluation episodes
(same seeds, deterministic actions, :func:`distirl.rl.learner.evaluate_policy`). Writes
``<run.out>/<run.name>-sb3-s<seed>/curve.csv`` (a row per evaluation, as they happen) and prints a JSON summary
(steps to ``--target``, wall time).
Needs the ``bench`` extra (``pip install --no-deps stable-baselines3`` keeps this venv's gymnasium).
"""
from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from distirl.hardware import cpu_info
from distirl.jobs.training import resolve_config
from distirl.rl.learner import evaluate_policy


class SB3Policy:
    """The policy interface :func:`evaluate_policy` needs, around an SB3 model."""

    discrete = False

    def __init__(self, model: Any) -> None:
        self.model = model

    def act(self, obs: np.ndarray, deterministic: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a, _ = self.model.predict(obs, deterministic=deterministic)
        return np.asarray(a, np.float32), np.zeros(len(a), np.float32), np.zeros(len(a), np.float32)

    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """The model's deterministic actions."""
        return self.act(obs, deterministic=True)[0]


def run(config: str, seed: int, target: float) -> dict[str, Any]:
    """Train SB3's SAC as ``config`` says; the evaluation curve and the steps to ``target``."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    _, cfg = resolve_config(config)
    torch.set_num_threads(cfg.learner.num_threads)
    s, every = cfg.sac, cfg.learner.train_batch_size * cfg.eval.every_updates
    folder = Path(cfg.run.out) / f"{cfg.run.name}-sb3-s{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    curve: list[dict[str, float]] = []
    start = time.perf_counter()
    fields = ["env_steps", "eval_return", "wall_s"]
    with open(folder / "curve.csv", "w", newline="") as fh:     # written as it grows: a stopped run keeps its curve
        csv.DictWriter(fh, fieldnames=fields).writeheader()

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % every == 0:
                value = evaluate_policy(SB3Policy(self.model), cfg.env, episodes=cfg.eval.episodes,
                                        first_seed=seed + cfg.eval.seed_offset)
                curve.append({"env_steps": self.num_timesteps, "eval_return": value,
                              "wall_s": time.perf_counter() - start})
                print(json.dumps(curve[-1]), flush=True)
                with open(folder / "curve.csv", "a", newline="") as fh:
                    csv.DictWriter(fh, fieldnames=fields).writerow(curve[-1])
            return True

    env = gym.make(cfg.env.id)
    model = SAC("MlpPolicy", env, learning_rate=s.lr, buffer_size=s.buffer_size, learning_starts=s.learning_starts,
                batch_size=s.batch_size, tau=s.tau, gamma=s.gamma, train_freq=1,
                gradient_steps=max(1, round(s.updates_per_step)),
                ent_coef=f"auto_{s.init_alpha}" if s.learn_alpha else s.init_alpha,
                target_entropy="auto" if s.target_entropy is None else s.target_entropy,
                policy_kwargs={"net_arch": list(cfg.policy.hidden),
                               "activation_fn": {"relu": torch.nn.ReLU, "tanh": torch.nn.Tanh}[cfg.policy.activation]},
                seed=seed, device="cpu", verbose=0)
    model.learn(total_timesteps=cfg.run.total_env_steps, callback=Evaluate())
    wall = time.perf_counter() - start
    reached = next((row for row in curve if row["eval_return"] >= target), None)
    summary = {"library": "stable-baselines3", "config": config, "seed": seed, "env_id": cfg.env.id,
               "env_steps": cfg.run.total_env_steps, "wall_s": wall, "target": target,
               "steps_to_target": reached["env_steps"] if reached else None,
               "wall_to_target_s": reached["wall_s"] if reached else None,
               "best_eval_return": max((row["eval_return"] for row in curve), default=float("nan")),
               "final_eval_return": curve[-1]["eval_return"] if curve else float("nan"), "cpu": cpu_info()}
    (folder / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def update_cost(config: str, steps: int, repeats: int) -> dict[str, Any]:
    """Milliseconds per gradient step of our SAC and SB3's at the config's widths and batch, on a buffer of random
    transitions, interleaved repeats on one torch thread each."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC as SB3SAC

    from distirl.nets.squashed import SquashedGaussianActor
    from distirl.rl.sac import SAC

    _, cfg = resolve_config(config)
    torch.set_num_threads(1)
    env = gym.make(cfg.env.id)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    ours = SAC(SquashedGaussianActor(env.observation_space, env.action_space, cfg.policy), cfg.sac, cfg.policy)
    rng = np.random.default_rng(0)
    b = cfg.sac.batch_size
    batch = {"obs": torch.randn(b, obs_dim), "actions": torch.rand(b, act_dim) * 2 - 1, "rewards": torch.randn(b),
             "next_obs": torch.randn(b, obs_dim), "terminated": torch.zeros(b)}
    sb3 = SB3SAC("MlpPolicy", env, batch_size=b, learning_rate=cfg.sac.lr, buffer_size=10_000, device="cpu",
                 policy_kwargs={"net_arch": list(cfg.policy.hidden)}, verbose=0)
    for _ in range(2_000):
        o = rng.normal(size=(1, obs_dim)).astype(np.float32)
        sb3.replay_buffer.add(o, o, rng.uniform(-1, 1, (1, act_dim)), rng.normal(size=1), np.zeros(1), [{}])
    sb3._logger = __import__("stable_baselines3.common.logger", fromlist=["configure"]).configure(None, [])
    ours_ms, sb3_ms = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            ours.update(batch)
        ours_ms.append(1000 * (time.perf_counter() - t0) / steps)
        t0 = time.perf_counter()
        sb3.train(gradient_steps=steps, batch_size=b)
        sb3_ms.append(1000 * (time.perf_counter() - t0) / steps)
    return {"config": config, "ms_per_step_ours": ours_ms, "ms_per_step_sb3": sb3_ms,
            "ratio_sb3_over_ours": float(np.median(sb3_ms) / np.median(ours_ms)), "cpu": cpu_info()}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", default="configs/sac_hopper.yaml")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--target", type=float, default=3000.0, help="eval return whose first reach is reported")
    parser.add_argument("--update-cost", type=int, default=0, metavar="STEPS",
                        help="instead of training: time STEPS gradient steps of ours and of SB3's, interleaved")
    parser.add_argument("--repeats", type=int, default=3, help="with --update-cost: interleaved repeats")
    args = parser.parse_args(argv)
    summary = update_cost(args.config, args.update_cost, args.repeats) if args.update_cost else \
        run(args.config, args.seed, args.target)
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
