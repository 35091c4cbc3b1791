"""Stable-Baselines3's SAC at the settings of one of our SAC configs, evaluated by our protocol.

``python -m bench.sac_baseline --config configs/sac_hopper.yaml --seed 0`` trains SB3's SAC with the config's
learning rate, discount, Polyak rate, batch, buffer, warm-up, replay ratio, network widths, temperature and step
budget; every ``learner.train_batch_size * eval.every_updates`` steps it plays the config's evaluation episodes
(same seeds, deterministic actions, :func:`distirl.rl.evaluation.evaluate_policy`). Writes
``<run.out>/<run.name>-sb3-s<seed>/curve.csv`` (a row per evaluation, as they happen) and prints a JSON summary
(steps to ``--target``, wall time). Every ``learner.train_batch_size * run.checkpoint_every`` steps it also writes
the model's weights, optimisers, temperature and replay buffer (``state-<step>.pt`` holding tensors only, and
``replay-<step>.npz``); ``--resume`` goes on from the newest of them with a fresh episode, so a resumed run is not
bitwise the uninterrupted one.
Needs the ``bench`` extra (``pip install --no-deps stable-baselines3`` keeps this venv's gymnasium).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from distirl.config import ConfigError
from distirl.hardware import cpu_info
from distirl.jobs.training import resolve_config
from distirl.rl.evaluation import evaluate_policy
from distirl.runs import read_rows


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


BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def save_state(model: Any, folder: Path, wall_s: float) -> Path:
    """Write ``model``'s learning state at its step count, point ``latest.json`` at it, drop older states."""
    import torch

    step, rb = int(model.num_timesteps), model.replay_buffer
    rows = rb.buffer_size if rb.full else rb.pos
    learned_alpha = getattr(model, "ent_coef_optimizer", None) is not None
    torch.save({"step": step, "wall_s": wall_s, "n_updates": int(model._n_updates),
                "policy": model.policy.state_dict(), "actor_opt": model.actor.optimizer.state_dict(),
                "critic_opt": model.critic.optimizer.state_dict(),
                "log_ent_coef": model.log_ent_coef.detach().clone() if learned_alpha else None,
                "ent_opt": model.ent_coef_optimizer.state_dict() if learned_alpha else None},
               folder / f"state-{step}.pt")
    np.savez(folder / f"replay-{step}.npz", step=step, pos=rb.pos, full=rb.full,
             **{name: getattr(rb, name)[:rows] for name in BUFFER_FIELDS})
    tmp = folder / "latest.json.tmp"
    tmp.write_text(json.dumps({"step": step}))
    os.replace(tmp, folder / "latest.json")
    for old in [*folder.glob("state-*.pt"), *folder.glob("replay-*.npz")]:
        if old.stem.split("-")[1] != str(step):
            old.unlink()
    return folder / f"state-{step}.pt"


def load_state(model: Any, folder: Path) -> tuple[int, float]:
    """Load the state ``latest.json`` names into ``model``; its step and training wall time so far."""
    import torch

    latest = folder / "latest.json"
    if not latest.exists():
        raise ConfigError(f"--resume: {latest} does not exist; no state was saved in {folder}")
    try:
        step = int(json.loads(latest.read_text())["step"])
    except (ValueError, KeyError, TypeError) as err:
        raise ConfigError(f"--resume: {latest} does not hold a step count ({err!r})") from None
    for path in (folder / f"state-{step}.pt", folder / f"replay-{step}.npz"):
        if not path.exists():
            raise ConfigError(f"--resume: {latest} names step {step}, but {path} does not exist")
    state = torch.load(folder / f"state-{step}.pt", weights_only=True)
    with np.load(folder / f"replay-{step}.npz") as replay:
        if int(state["step"]) != step or int(replay["step"]) != step:
            raise ConfigError(f"--resume: {folder} holds state {state['step']} and replay {int(replay['step'])}, "
                              f"latest.json says {step}")
        rb = model.replay_buffer
        for name in BUFFER_FIELDS:
            saved = replay[name]
            if saved.shape[1:] != getattr(rb, name).shape[1:] or len(saved) > rb.buffer_size:
                raise ConfigError(f"--resume: replay field {name!r} has shape {saved.shape}, the config's buffer "
                                  f"{getattr(rb, name).shape}")
            getattr(rb, name)[:len(saved)] = saved
        rb.pos, rb.full = int(replay["pos"]), bool(replay["full"])
    model.policy.load_state_dict(state["policy"])
    model.actor.optimizer.load_state_dict(state["actor_opt"])
    model.critic.optimizer.load_state_dict(state["critic_opt"])
    if state["log_ent_coef"] is not None:
        with torch.no_grad():
            model.log_ent_coef.copy_(state["log_ent_coef"])
        model.ent_coef_optimizer.load_state_dict(state["ent_opt"])
    model.num_timesteps, model._n_updates = step, int(state["n_updates"])
    return step, float(state["wall_s"])


def run(config: str, seed: int, target: float, resume: bool = False) -> dict[str, Any]:
    """Train SB3's SAC as ``config`` says (from its saved state with ``resume``); the evaluation curve and the steps
    to ``target``."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    _, cfg = resolve_config(config)
    torch.set_num_threads(cfg.learner.num_threads)
    every = cfg.learner.train_batch_size * cfg.eval.every_updates
    save_every = cfg.learner.train_batch_size * cfg.run.checkpoint_every
    folder = Path(cfg.run.out) / f"{cfg.run.name}-sb3-s{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    fields = ["env_steps", "eval_return", "wall_s"]
    model = make_model(cfg, seed)
    if not resume:                                              # a fresh run never resumes an older one's state
        for old in [folder / "latest.json", *folder.glob("state-*.pt"), *folder.glob("replay-*.npz")]:
            old.unlink(missing_ok=True)
    done, wall_before = load_state(model, folder) if resume else (0, 0.0)
    curve = [row for row in read_curve(folder / "curve.csv") if row["env_steps"] <= done] if resume else []
    with open(folder / "curve.csv", "w", newline="") as fh:     # written as it grows: a stopped run keeps its curve
        csv.DictWriter(fh, fieldnames=fields).writeheader()
        csv.DictWriter(fh, fieldnames=fields).writerows(curve)
    start = time.perf_counter() - wall_before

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
            if self.num_timesteps % save_every == 0:
                save_state(self.model, folder, time.perf_counter() - start)
            return True

    model.learn(total_timesteps=cfg.run.total_env_steps - done, callback=Evaluate(), reset_num_timesteps=not resume)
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


def make_model(cfg: Any, seed: int) -> Any:
    """SB3's SAC at the settings of the resolved config ``cfg``."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC

    s = cfg.sac
    return SAC("MlpPolicy", gym.make(cfg.env.id), learning_rate=s.lr, buffer_size=s.buffer_size,
               learning_starts=s.learning_starts, batch_size=s.batch_size, tau=s.tau, gamma=s.gamma, train_freq=1,
               gradient_steps=max(1, round(s.updates_per_step)),
               ent_coef=f"auto_{s.init_alpha}" if s.learn_alpha else s.init_alpha,
               target_entropy="auto" if s.target_entropy is None else s.target_entropy,
               policy_kwargs={"net_arch": list(cfg.policy.hidden),
                              "activation_fn": {"relu": torch.nn.ReLU, "tanh": torch.nn.Tanh}[cfg.policy.activation]},
               seed=seed, device="cpu", verbose=0)


def read_curve(path: Path) -> list[dict[str, float]]:
    """The rows of a ``curve.csv``; none if it does not exist."""
    return [{"env_steps": int(r["env_steps"]), "eval_return": float(r["eval_return"]), "wall_s": float(r["wall_s"])}
            for r in read_rows(path)] if path.exists() else []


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
    parser.add_argument("--resume", action="store_true", help="go on from the newest saved state of this seed's run")
    args = parser.parse_args(argv)
    summary = update_cost(args.config, args.update_cost, args.repeats) if args.update_cost else \
        run(args.config, args.seed, args.target, resume=args.resume)
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
