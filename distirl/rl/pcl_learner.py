"""The PCL learner: each policy version trains on the newest rollout fragments (T steps x M envs, contiguous per env:
the paths PCL cuts its sub-trajectories from) together with paths replayed from earlier fragments."""
from __future__ import annotations

from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from distirl.config import ConfigError
from distirl.envs.make import EnvConfig, spaces_of
from distirl.hardware import keep_heap
from distirl.nets.checkpoint import (
    CheckpointError,
    check_keys,
    check_reward_learner_state,
    checkpoint_bytes,
    load_checkpoint,
    restore_section,
)
from distirl.nets.collective import Collective
from distirl.nets.device import resolve_device
from distirl.nets.policy import ActorCritic, PolicyConfig
from distirl.rl.evaluation import EvalConfig, evaluate_policy
from distirl.rl.learner import LearnerConfig
from distirl.rl.path_replay import PathReplay, fragment_paths, restored_replay
from distirl.rl.pcl import PATH_FIELDS, PCL, PCLConfig
from distirl.rl.rollback import StatePart, UpdateGuard, tree_finite
from distirl.types import Fragment


def check_pcl_env(env: EnvConfig) -> None:
    """A ConfigError naming ``learner.algorithm`` unless ``env.id`` has a Discrete action space (PCL here trains a
    categorical policy)."""
    _, act_space = spaces_of(env)
    if not isinstance(act_space, gym.spaces.Discrete):
        raise ConfigError(f"learner.algorithm: pcl needs a Discrete action space; env.id {env.id!r} has {act_space}")


def replayed_paths(new: int, share: float) -> int:
    """Replayed paths to add to ``new`` on-policy ones so that they make ``share`` of the batch."""
    return int(round(new * share / (1.0 - share)))


class PCLLearner:
    """Holds the policy and value networks (an :class:`ActorCritic`), the PCL update and the path replay; the same
    interface as :class:`~distirl.rl.learner.Learner`, so both backends drive it unchanged.

    A policy version is ``learner.train_batch_size`` received steps. Nothing is dropped for policy lag: the
    consistency holds along paths of any behaviour policy. The admission audit of log-probabilities does not apply:
    the update never reads a fragment's ``log_probs`` (it takes log pi of the current policy)."""

    def __init__(self, *, env: EnvConfig, policy: PolicyConfig, learner: LearnerConfig, pcl: PCLConfig = PCLConfig(),
                 evaluation: EvalConfig = EvalConfig(), seed: int = 0) -> None:
        torch.set_num_threads(learner.num_threads)
        keep_heap()
        torch.manual_seed(seed)
        self.env_config, self.config, self.pcl, self.eval_config, self.seed = env, learner, pcl, evaluation, seed
        check_pcl_env(env)
        obs_space, act_space = spaces_of(env)
        self.device = resolve_device(learner.device)
        self.policy = ActorCritic(obs_space, act_space, policy).to(self.device)
        self.algorithm = PCL(self.policy, pcl)
        self.replay: PathReplay | None = None           # made at the first fragment, whose length it takes
        self.rng = np.random.default_rng(seed)
        self.version = self.env_steps = self.trained_steps = self.gradient_steps = 0
        self.dropped_stale = 0          # always 0: kept for the shared metrics
        self.pending: list[Fragment] = []
        self.pending_steps = 0
        self.episode_returns: deque[float] = deque(maxlen=100)
        self.episodes = 0
        parts: dict[str, StatePart] = {
            "policy": (self.policy.get_weights, self.policy.set_weights),     # networks and obs statistics
            "algorithm": (self.algorithm.state, self.algorithm.load_state)}
        self.guard = UpdateGuard(parts, checked=("policy",))

    def check_behaviour(self, fragment: Fragment) -> None:
        """The admission gate's check: none, since the update never reads a fragment's log-probabilities."""

    def add(self, fragment: Fragment) -> bool:
        """Admit ``fragment`` for the next version (whatever its policy lag); always True."""
        self.env_steps += fragment.num_steps
        self.episode_returns.extend(fragment.episode_returns.tolist())
        self.episodes += len(fragment.episode_returns)
        self.pending.append(fragment)
        self.pending_steps += fragment.num_steps
        return True

    def join(self, collective: Collective) -> None:
        """PCL trains in one learner (``learner.num_learners: 1``)."""
        if collective.world_size > 1:
            raise ValueError("learner.algorithm pcl cannot train in a learner group")

    def discard_pending(self) -> None:
        """Drop the admitted fragments not yet trained on."""
        self.pending, self.pending_steps = [], 0

    def ready(self) -> bool:
        """Enough admitted steps for one version."""
        return self.pending_steps >= self.config.train_batch_size

    def _batch(self, new: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        """The new paths and a fresh uniform replay sample, concatenated along the path axis, as tensors."""
        n_replay = replayed_paths(new["rewards"].shape[1], self.pcl.replay_share)
        if self.replay is not None and len(self.replay) and n_replay:
            old = self.replay.sample(n_replay, self.rng)
            new = {f: np.concatenate([new[f], old[f]], axis=1) for f in PATH_FIELDS}
        return {f: torch.as_tensor(v, device=self.device) for f, v in new.items()}

    def update(self) -> dict[str, float]:
        """``pcl.gradient_steps`` steps on the pending fragments plus replayed paths, then those fragments join the
        replay; bumps the policy version. An update whose losses or weights come out non-finite is rolled back
        (:class:`~distirl.rl.rollback.UpdateGuard`: networks, observation statistics, optimiser) and counted in
        ``nonfinite_updates``; its fragments are dropped (not replayed) and the version still moves on."""
        fragments, self.pending, self.pending_steps = self.pending, [], 0
        steps = sum(f.num_steps for f in fragments)
        sums: dict[str, float] = {}
        n = 0
        with self.guard.update("pcl update") as step:
            for f in fragments:
                self.policy.obs_rms.update(f.obs.reshape(-1, f.obs.shape[-1]))
            parts = [fragment_paths(f) for f in fragments]
            new = {k: np.concatenate([p[k] for p in parts], axis=1) for k in PATH_FIELDS}
            for _ in range(self.pcl.gradient_steps):
                losses = self.algorithm.update(self._batch(new))
                n += 1
                for k, v in losses.items():
                    sums[k] = sums.get(k, 0.0) + v
                if not tree_finite(losses):
                    step.losses = losses
                    break
        metrics = {k: v / n for k, v in sums.items()} if n else {}
        if not step.rolled_back:
            if self.replay is None:
                self.replay = PathReplay(self.pcl.replay_capacity, new["rewards"].shape[0], self.policy.obs_dim)
            self.replay.add(new)
            self.gradient_steps += n
            self.trained_steps += steps
        self.version += 1
        metrics.update(policy_version=self.version, batch_steps=steps, gradient_steps=self.gradient_steps,
                       replay_size=len(self.replay) if self.replay is not None else 0,
                       mean_policy_lag=float(np.mean([self.version - 1 - f.policy_version for f in fragments]))
                       if fragments else 0.0, env_steps=self.env_steps, dropped_stale=0, episodes=self.episodes,
                       nonfinite_updates=self.guard.count)
        if self.episode_returns:
            metrics["train_return"] = float(np.mean(self.episode_returns))
        return metrics

    def weights(self) -> dict[str, np.ndarray]:
        """Policy and value weights and normaliser statistics (one policy version)."""
        return self.policy.get_weights()

    def evaluate(self, episodes: int | None = None) -> float:
        """Mean true return of the deterministic (most probable action) policy over fresh evaluation episodes."""
        return evaluate_policy(self.policy, self.env_config, episodes=episodes or self.eval_config.episodes,
                               first_seed=self.seed + self.eval_config.seed_offset)

    def state_tree(self) -> dict[str, Any]:
        """The checkpoint as plain data: weights, the optimiser (section ``pcl``), counters, the replay sampling RNG
        and the path replay."""
        ckpt: dict[str, Any] = {
            "weights": self.weights(), "pcl": self.algorithm.state(), "version": self.version,
            "env_steps": self.env_steps, "trained_steps": self.trained_steps, "episodes": self.episodes,
            "gradient_steps": self.gradient_steps, "dropped_stale": 0, "nonfinite_updates": self.guard.count,
            "rng": self.rng.bit_generator.state,
            "architecture": {k: tuple(v.shape) for k, v in self.policy.state_dict().items()}}
        if self.replay is not None:
            ckpt["replay"] = {**self.replay.state(), "length": self.replay.length}
        return ckpt

    def state(self) -> bytes:
        """Checkpoint bytes of :meth:`state_tree`."""
        return checkpoint_bytes(self.state_tree())

    def load_state(self, data: bytes, source: str = "checkpoint") -> None:
        """Restore :meth:`state` (no code runs while loading); a ValueError names ``source`` and the key when it does
        not fit."""
        self.load_state_tree(load_checkpoint(data, source), source)

    @staticmethod
    def check_state_tree(ckpt: Any, source: str = "checkpoint", *, reward_learner: bool | None = None) -> None:
        """A :class:`~distirl.nets.checkpoint.CheckpointError` naming ``source`` and the key unless ``ckpt`` has the
        sections and counters of :meth:`state_tree` with their types and no reward learner's state."""
        if not isinstance(ckpt, dict) or "pcl" not in ckpt:
            held = ""
            if isinstance(ckpt, dict):
                other = [k for k in ("sac", "td3") if k in ckpt] + (["optimizer"] if "optimizer" in ckpt else [])
                if other:
                    held = f": it holds another learner's state (key '{other[0]}')"
            raise CheckpointError(f"{source}: not a checkpoint of a pcl learner (key 'pcl' is missing){held}")
        check_keys(ckpt, {"weights": dict, "pcl": dict, "version": int, "env_steps": int, "trained_steps": int,
                          "episodes": int, "gradient_steps": int, "rng": dict}, source,
                   optional={"nonfinite_updates": int, "replay": dict, "architecture": dict, "dropped_stale": int})
        if "replay" in ckpt:
            check_keys(ckpt["replay"], {"length": int, "added": int}, source, where="replay.")
        check_reward_learner_state(ckpt, source, False if reward_learner is None else reward_learner)

    def restore_replay(self, state: dict[str, Any]) -> None:
        """Restore the path replay of a checkpoint (``replay`` section)."""
        self.replay = restored_replay(state, self.pcl.replay_capacity, self.policy.obs_dim)

    def load_state_tree(self, ckpt: dict[str, Any], source: str = "checkpoint") -> None:
        """Restore a checkpoint tree that :func:`~distirl.nets.checkpoint.load_checkpoint` read; a
        :class:`~distirl.nets.checkpoint.CheckpointError` naming ``source`` and the key when it is not this
        learner's."""
        self.check_state_tree(ckpt, source)
        restore_section(source, "weights", self.policy.set_weights, ckpt)
        restore_section(source, "pcl", self.algorithm.load_state, ckpt)
        for key in ("version", "env_steps", "trained_steps", "episodes", "gradient_steps"):
            setattr(self, key, int(ckpt[key]))
        self.guard.count = int(ckpt.get("nonfinite_updates", 0))
        restore_section(source, "rng", lambda state: setattr(self.rng.bit_generator, "state", state), ckpt)
        if "replay" in ckpt:
            restore_section(source, "replay", self.restore_replay, ckpt)
