"""The learner's logic as a plain object: admit fragments, assemble batches, update, evaluate.

The Ray ``LearnerWorker`` and the serial runner both drive this same object.
"""
from __future__ import annotations

import io
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Literal, Protocol

import numpy as np
import torch

from distirl.data.demos import Transitions
from distirl.envs.make import EnvConfig, as_float32, make_env, spaces_of
from distirl.nets.policy import ActorCritic, PolicyConfig
from distirl.rl.gae import gae
from distirl.rl.ppo import PPO, PPOConfig
from distirl.rl.trpo import TRPO, TRPOConfig
from distirl.types import Batch, Fragment

RewardFn = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


class RewardLearner(Protocol):
    """What the learner needs from a reward learner (GAIL, VAIL, AIRL in :mod:`distirl.irl`)."""

    needs_log_probs: bool

    def reward(self, obs: np.ndarray, act: np.ndarray, next_obs: np.ndarray, done: np.ndarray) -> np.ndarray: ...
    def update(self, policy: Transitions, expert: Transitions) -> dict[str, float]: ...
    def evaluate(self, policy: Transitions, expert: Transitions) -> dict[str, float]: ...
    def state(self) -> dict[str, Any]: ...
    def load_state(self, state: dict[str, Any]) -> None: ...


@dataclass(frozen=True)
class LearnerConfig:
    """Batching and staleness rules of the learner."""

    algorithm: Literal["ppo", "trpo"] = "ppo"
    """Policy optimiser (a registry name: ``ppo`` or ``trpo``)."""
    train_batch_size: int = 4096
    """Environment steps per update (whole fragments are taken, so a batch may be slightly larger)."""
    max_policy_lag: int = 1
    """Fragments produced more than this many versions ago are dropped and counted."""
    num_threads: int = 1
    """torch threads of the learner process."""
    disc_updates: int = 1
    """Reward-learner (discriminator) updates per iteration, each one pass over the policy batch."""
    disc_stop_accuracy: float = 0.0
    """Stop training the discriminator once both its expert and policy accuracies exceed this
    (the seed's 0.8); 0 disables."""
    disc_stop_permanent: bool = True
    """True: once stopped, never train it again (the seed's rule); False: skip only the iterations
    whose fresh batch it already classifies above the threshold."""

    def __post_init__(self) -> None:
        if self.train_batch_size < 1 or self.max_policy_lag < 0 or self.num_threads < 1:
            raise ValueError("learner.train_batch_size >= 1, max_policy_lag >= 0 and num_threads >= 1 are required")
        if self.disc_updates < 0 or not 0.0 <= self.disc_stop_accuracy <= 1.0:
            raise ValueError("learner.disc_updates >= 0 and learner.disc_stop_accuracy in [0, 1] are required")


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
    """Holds the policy and its optimiser; turns admitted fragments into policy versions.

    With a reward learner (``reward_learner``, a zero-argument factory so that it can travel to a Ray
    actor) and ``expert`` transitions, each update first trains the reward learner on (policy batch,
    expert data), then relabels the batch with its rewards, then takes the policy step (GAIL's order).
    ``policy_init(policy) -> metrics`` runs once on the fresh policy (a behavioural-cloning warm start).
    """

    def __init__(self, *, env: EnvConfig, policy: PolicyConfig, ppo: PPOConfig, learner: LearnerConfig,
                 evaluation: EvalConfig = EvalConfig(), seed: int = 0, trpo: TRPOConfig = TRPOConfig(),
                 reward_learner: Callable[[], RewardLearner] | None = None, expert: Transitions | None = None,
                 policy_init: Callable[[ActorCritic], dict[str, float]] | None = None) -> None:
        torch.set_num_threads(learner.num_threads)
        torch.manual_seed(seed)
        self.env_config, self.config, self.eval_config, self.seed = env, learner, evaluation, seed
        obs_space, act_space = spaces_of(env)
        self.policy = ActorCritic(obs_space, act_space, policy)
        if learner.algorithm == "trpo":
            self.algorithm: PPO | TRPO = TRPO(self.policy, trpo, seed=seed)
            self.gamma, self.lam = trpo.gamma, trpo.lam
        else:
            self.algorithm = PPO(self.policy, ppo, seed=seed)
            self.gamma, self.lam = ppo.gamma, ppo.lam
        self.init_metrics = policy_init(self.policy) if policy_init is not None else {}
        self._act_bounds = None if self.policy.discrete else (act_space.low, act_space.high)
        self.reward_learner = reward_learner() if reward_learner is not None else None
        if self.reward_learner is not None and expert is None:
            raise ValueError("a reward learner needs expert transitions")
        self.expert = expert
        self.disc_active = True
        self.version = 0
        self.env_steps = 0          # steps received (admitted or dropped)
        self.trained_steps = 0
        self.dropped_stale = 0      # fragments dropped for policy lag
        self.pending: list[Fragment] = []
        self.pending_steps = 0
        self.episode_returns: deque[float] = deque(maxlen=100)
        self.episodes = 0
        self.reward_fn: RewardFn | None = self._relabel if self.reward_learner is not None else None
        self._last_rewards: list[np.ndarray] = []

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
        reward_metrics = self.update_reward_learner(fragments) if self.reward_learner is not None else {}
        for f in fragments:
            self.policy.obs_rms.update(f.obs.reshape(-1, f.obs.shape[-1]))
        self._last_rewards = []
        batch = fragments_to_batch(fragments, self.policy, self.gamma, self.lam, self.reward_fn)
        metrics = self.algorithm.update(batch)
        metrics.update(reward_metrics)
        if self._last_rewards:
            metrics["irl_reward_mean"] = float(np.mean(np.concatenate(self._last_rewards)))
        self.version += 1
        self.trained_steps += len(batch)
        lags = [self.version - 1 - f.policy_version for f in fragments]
        metrics.update(policy_version=self.version, batch_steps=len(batch), mean_policy_lag=float(np.mean(lags)),
                       env_steps=self.env_steps, dropped_stale=self.dropped_stale, episodes=self.episodes)
        if self.episode_returns:
            metrics["train_return"] = float(np.mean(self.episode_returns))
        return metrics

    def _clip(self, actions: np.ndarray) -> np.ndarray:
        """Actions as the env received them (clipped to the Box bounds), the form demonstrations store."""
        if self._act_bounds is None:
            return actions
        return np.clip(actions, *self._act_bounds).astype(np.float32)

    def _relabel(self, obs: np.ndarray, act: np.ndarray, next_obs: np.ndarray, done: np.ndarray) -> np.ndarray:
        """The reward learner's reward of a flat batch (actions clipped as the env saw them)."""
        r = np.asarray(self.reward_learner.reward(obs, self._clip(act), next_obs, done), np.float32)
        self._last_rewards.append(r)
        return r

    def _with_log_probs(self, t: Transitions, raw_actions: np.ndarray) -> Transitions:
        """``t`` with log pi(a|s) of the current policy (for reward learners that need it)."""
        with torch.no_grad():
            dist = self.policy.distribution(self.policy.normalize(t.obs))
            lp = self.policy.log_prob(dist, torch.as_tensor(raw_actions)).numpy().astype(np.float32)
        return Transitions(t.obs, t.actions, t.next_obs, t.done, lp)

    def update_reward_learner(self, fragments: list[Fragment]) -> dict[str, float]:
        """Train the reward learner on the fragments' transitions and the expert data (stop rule applied)."""
        rl, cfg = self.reward_learner, self.config
        raw = np.concatenate([f.actions.reshape(f.num_steps, *f.actions.shape[2:]) for f in fragments])
        policy = Transitions(obs=np.concatenate([f.obs.reshape(f.num_steps, -1) for f in fragments]),
                             actions=self._clip(raw),
                             next_obs=np.concatenate([f.next_obs.reshape(f.num_steps, -1) for f in fragments]),
                             done=np.concatenate([f.terminated.reshape(-1) for f in fragments]))
        expert = self.expert
        if rl.needs_log_probs:
            policy = self._with_log_probs(policy, raw)
            expert = self._with_log_probs(expert, expert.actions)
        thr = cfg.disc_stop_accuracy
        train = self.disc_active and cfg.disc_updates > 0
        if train and thr > 0 and not cfg.disc_stop_permanent:
            acc = rl.evaluate(policy, expert)
            train = not (acc["expert_acc"] > thr and acc["policy_acc"] > thr)
        out: dict[str, float] = {}
        if train:
            for _ in range(cfg.disc_updates):
                out = rl.update(policy, expert)
        else:
            out = rl.evaluate(policy, expert)
        if train and thr > 0 and cfg.disc_stop_permanent and out["expert_acc"] > thr and out["policy_acc"] > thr:
            self.disc_active = False
        out["disc_trained"] = float(train)
        return out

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
        ckpt = {"weights": self.weights(), "optimizer": self.algorithm.optimizer.state_dict(),
                "version": self.version, "env_steps": self.env_steps, "trained_steps": self.trained_steps,
                "episodes": self.episodes, "dropped_stale": self.dropped_stale,
                "architecture": {k: tuple(v.shape) for k, v in self.policy.state_dict().items()}}
        if self.reward_learner is not None:
            ckpt["reward_learner"] = self.reward_learner.state()
            ckpt["disc_active"] = self.disc_active
        torch.save(ckpt, buf)
        return buf.getvalue()

    def load_state(self, data: bytes) -> None:
        """Restore :meth:`state`; a checkpoint of another architecture is a ValueError naming the parameter."""
        ckpt: dict[str, Any] = torch.load(io.BytesIO(data), weights_only=False)
        self.policy.set_weights(ckpt["weights"])
        self.algorithm.optimizer.load_state_dict(ckpt["optimizer"])
        for key in ("version", "env_steps", "trained_steps", "episodes", "dropped_stale"):
            setattr(self, key, int(ckpt[key]))
        if self.reward_learner is not None and "reward_learner" in ckpt:
            self.reward_learner.load_state(ckpt["reward_learner"])
            self.disc_active = bool(ckpt.get("disc_active", True))
