"""The learner's logic as a plain object: admit fragments, assemble batches, update, evaluate.

The Ray ``LearnerWorker`` and the serial runner both drive this same object.
"""
from __future__ import annotations

import io
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Literal

import numpy as np
import torch

from distirl.envs.make import EnvConfig, as_float32, make_env, spaces_of
from distirl.nets.policy import ActorCritic, PolicyConfig
from distirl.rl.gae import gae
from distirl.rl.ppo import PPO, PPOConfig
from distirl.types import Batch, Fragment

RewardFn = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class LearnerConfig:
    """Batching and staleness rules of the learner."""

    algorithm: Literal["ppo"] = "ppo"
    """Policy optimiser (a registry name)."""
    train_batch_size: int = 4096
    """Environment steps per update (whole fragments are taken, so a batch may be slightly larger)."""
    max_policy_lag: int = 1
    """Fragments produced more than this many versions ago are dropped and counted."""
    num_threads: int = 1
    """torch threads of the learner process."""

    def __post_init__(self) -> None:
        if self.train_batch_size < 1 or self.max_policy_lag < 0 or self.num_threads < 1:
            raise ValueError("learner.train_batch_size >= 1, max_policy_lag >= 0 and num_threads >= 1 are required")


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation protocol: a separate env, the deterministic policy, true reward."""

    episodes: int = 10
    """Episodes per evaluation."""
    every_updates: int = 5
    """Evaluate after every this many updates (and at the end)."""
    target_return: float = float("inf")
    """Stop training once an evaluation reaches this mean return."""
    seed_offset: int = 10_000
    """Evaluation env seeds start at run.seed + seed_offset."""

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.every_updates < 1:
            raise ValueError("eval.episodes and eval.every_updates must be >= 1")


def fragments_to_batch(fragments: list[Fragment], policy: ActorCritic, gamma: float, lam: float,
                       reward_fn: RewardFn | None = None) -> Batch:
    """Flatten fragments into a batch with GAE advantages from the current critic.

    ``reward_fn(obs, act, next_obs, done) -> (N,)``, when given, replaces the env reward (IRL).
    """
    obs, acts, lps, advs, rets, vals = [], [], [], [], [], []
    for f in fragments:
        t, m = f.rewards.shape
        flat_obs = f.obs.reshape(t * m, -1)
        flat_next = f.next_obs.reshape(t * m, -1)
        with torch.no_grad():
            v = policy.value(policy.normalize(flat_obs)).numpy().reshape(t, m)
            nv = policy.value(policy.normalize(flat_next)).numpy().reshape(t, m)
        rewards = f.rewards
        if reward_fn is not None:
            flat_act = f.actions.reshape(t * m, *f.actions.shape[2:])
            done = (f.terminated | f.truncated).reshape(-1)
            rewards = np.asarray(reward_fn(flat_obs, flat_act, flat_next, done), np.float32).reshape(t, m)
        adv = gae(rewards, v, nv, f.terminated, f.truncated, gamma, lam)
        obs.append(flat_obs)
        acts.append(f.actions.reshape(t * m, *f.actions.shape[2:]))
        lps.append(f.log_probs.reshape(-1))
        advs.append(adv.reshape(-1))
        vals.append(v.reshape(-1).astype(np.float32))
        rets.append((adv + v).reshape(-1).astype(np.float32))
    return Batch(obs=np.concatenate(obs), actions=np.concatenate(acts), log_probs=np.concatenate(lps),
                 advantages=np.concatenate(advs), returns=np.concatenate(rets), values=np.concatenate(vals))


class Learner:
    """Holds the policy and its optimiser; turns admitted fragments into policy versions."""

    def __init__(self, *, env: EnvConfig, policy: PolicyConfig, ppo: PPOConfig, learner: LearnerConfig,
                 evaluation: EvalConfig = EvalConfig(), seed: int = 0) -> None:
        torch.set_num_threads(learner.num_threads)
        torch.manual_seed(seed)
        self.env_config, self.config, self.eval_config, self.seed = env, learner, evaluation, seed
        obs_space, act_space = spaces_of(env)
        self.policy = ActorCritic(obs_space, act_space, policy)
        self.algorithm = PPO(self.policy, ppo, seed=seed)
        self.gamma, self.lam = ppo.gamma, ppo.lam
        self.version = 0
        self.env_steps = 0          # steps received (admitted or dropped)
        self.trained_steps = 0
        self.dropped_stale = 0      # fragments dropped for policy lag
        self.pending: list[Fragment] = []
        self.pending_steps = 0
        self.episode_returns: deque[float] = deque(maxlen=100)
        self.episodes = 0
        self.reward_fn: RewardFn | None = None

    def add(self, fragment: Fragment) -> bool:
        """Admit a fragment unless it is older than ``max_policy_lag`` versions; True when admitted."""
        self.env_steps += fragment.num_steps
        self.episode_returns.extend(fragment.episode_returns.tolist())
        self.episodes += len(fragment.episode_returns)
        if self.version - fragment.policy_version > self.config.max_policy_lag:
            self.dropped_stale += 1
            return False
        self.pending.append(fragment)
        self.pending_steps += fragment.num_steps
        return True

    def ready(self) -> bool:
        """Enough admitted steps for one update."""
        return self.pending_steps >= self.config.train_batch_size

    def update(self) -> dict[str, float]:
        """One policy update on the pending fragments; bumps the policy version."""
        fragments, self.pending, self.pending_steps = self.pending, [], 0
        for f in fragments:
            self.policy.obs_rms.update(f.obs.reshape(-1, f.obs.shape[-1]))
        batch = fragments_to_batch(fragments, self.policy, self.gamma, self.lam, self.reward_fn)
        metrics = self.algorithm.update(batch)
        self.version += 1
        self.trained_steps += len(batch)
        lags = [self.version - 1 - f.policy_version for f in fragments]
        metrics.update(policy_version=self.version, batch_steps=len(batch), mean_policy_lag=float(np.mean(lags)),
                       env_steps=self.env_steps, dropped_stale=self.dropped_stale, episodes=self.episodes)
        if self.episode_returns:
            metrics["train_return"] = float(np.mean(self.episode_returns))
        return metrics

    def weights(self) -> dict[str, np.ndarray]:
        """Current policy weights and normaliser statistics."""
        return self.policy.get_weights()

    def evaluate(self, episodes: int | None = None) -> float:
        """Mean true return of the deterministic policy over fresh evaluation episodes."""
        n = episodes or self.eval_config.episodes
        env = make_env(self.env_config)
        returns = []
        try:
            for i in range(n):
                obs, _ = env.reset(seed=self.seed + self.eval_config.seed_offset + i)
                total, done = 0.0, False
                while not done:
                    a, _, _ = self.policy.act(as_float32(obs)[None], deterministic=True)
                    a = a[0]
                    if not self.policy.discrete:
                        a = np.clip(a, env.action_space.low, env.action_space.high)
                    obs, r, term, trunc, _ = env.step(a)
                    total += float(r)
                    done = term or trunc
                returns.append(total)
        finally:
            env.close()
        return float(np.mean(returns))

    def state(self) -> bytes:
        """Checkpoint bytes: weights, optimiser, counters."""
        buf = io.BytesIO()
        torch.save({"weights": self.weights(), "optimizer": self.algorithm.optimizer.state_dict(),
                    "version": self.version, "env_steps": self.env_steps, "trained_steps": self.trained_steps,
                    "episodes": self.episodes, "dropped_stale": self.dropped_stale,
                    "architecture": {k: tuple(v.shape) for k, v in self.policy.state_dict().items()}}, buf)
        return buf.getvalue()

    def load_state(self, data: bytes) -> None:
        """Restore :meth:`state`; a checkpoint of another architecture is a ValueError naming the parameter."""
        ckpt: dict[str, Any] = torch.load(io.BytesIO(data), weights_only=False)
        self.policy.set_weights(ckpt["weights"])
        self.algorithm.optimizer.load_state_dict(ckpt["optimizer"])
        for key in ("version", "env_steps", "trained_steps", "episodes", "dropped_stale"):
            setattr(self, key, int(ckpt[key]))
