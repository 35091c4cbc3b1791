"""Rollout sampling: a vector env stepped by a CPU copy of the policy, cut into fragments."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from distirl.envs.make import EnvConfig, make_vector_env, spaces_of
from distirl.nets.policy import ActorCritic, PolicyConfig
from distirl.nets.squashed import DeterministicActor, PolicyKind, SquashedGaussianActor, make_policy
from distirl.types import Fragment


@dataclass(frozen=True)
class RolloutConfig:
    """How a rollout worker cuts its stream."""

    fragment_length: int = 128
    """Steps T per environment copy in one fragment (a fragment holds T * num_envs steps)."""
    throttle: bool = True
    """Workers sample at most their share of one batch per policy version, ``learner.max_policy_lag``
    versions ahead (on-policy flow control); False lets them sample freely."""

    def __post_init__(self) -> None:
        if self.fragment_length < 1:
            raise ValueError(f"rollout.fragment_length must be >= 1, got {self.fragment_length}")


class FaultInjected(RuntimeError):
    """Raised by a sampler told to fail at a given step (failure tests)."""


class Sampler:
    """Steps ``env.num_envs`` copies with the local policy and returns :class:`Fragment` s."""

    def __init__(self, *, env: EnvConfig, policy: PolicyConfig, rollout: RolloutConfig, actor_id: int,
                 seed: int, fail_at_step: int = -1, kind: PolicyKind = "gaussian", random_steps: int = 0) -> None:
        torch.set_num_threads(1)
        self.actor_id = actor_id
        self.config = rollout
        obs_space, act_space = spaces_of(env)
        self.policy: ActorCritic | SquashedGaussianActor | DeterministicActor = make_policy(obs_space, act_space,
                                                                                            policy, kind)
        self.random_steps = random_steps
        self._rng = np.random.default_rng(seed)
        self.policy_version = 0
        self.envs = make_vector_env(env)
        self.obs = self.envs.reset(seed=seed)
        self._ep_return = np.zeros(env.num_envs, np.float64)
        self._ep_length = np.zeros(env.num_envs, np.int64)
        self._low, self._high = (None, None) if self.policy.discrete else (act_space.low, act_space.high)
        self.seq = 0
        self.steps = 0
        self.fail_at_step = fail_at_step

    def set_weights(self, version: int, weights: dict[str, np.ndarray]) -> None:
        """Adopt the learner's weights (and normaliser statistics) of ``version``."""
        self.policy.set_weights(weights)
        self.policy_version = version

    def sample(self) -> Fragment:
        """Step every copy ``fragment_length`` times."""
        t_len, m = self.config.fragment_length, self.obs.shape[0]
        obs_buf = np.empty((t_len, *self.obs.shape), np.float32)
        next_buf = np.empty_like(obs_buf)
        act_shape = (t_len, m) if self.policy.discrete else (t_len, m, self.policy.act_dim)
        act_buf = np.empty(act_shape, np.int64 if self.policy.discrete else np.float32)
        rew, term, trunc = np.empty((t_len, m), np.float32), np.empty((t_len, m), bool), np.empty((t_len, m), bool)
        logp, val = np.empty((t_len, m), np.float32), np.empty((t_len, m), np.float32)
        ep_returns: list[float] = []
        ep_lengths: list[int] = []
        for t in range(t_len):
            if 0 <= self.fail_at_step <= self.steps:
                raise FaultInjected(f"worker {self.actor_id}: injected failure at step {self.steps}")
            a, lp, v = self.uniform_actions(m) if self.steps < self.random_steps else self.policy.act(self.obs)
            env_a = a if self._low is None else np.clip(a, self._low, self._high)
            next_obs, r, te, tr, true_next = self.envs.step(env_a)
            obs_buf[t], next_buf[t], act_buf[t] = self.obs, true_next, a
            rew[t], term[t], trunc[t], logp[t], val[t] = r, te, tr, lp, v
            self._ep_return += r
            self._ep_length += 1
            for i in np.flatnonzero(np.logical_or(te, tr)):
                ep_returns.append(float(self._ep_return[i]))
                ep_lengths.append(int(self._ep_length[i]))
                self._ep_return[i] = 0.0
                self._ep_length[i] = 0
            self.obs = next_obs
            self.steps += m
        frag = Fragment(obs=obs_buf, next_obs=next_buf, actions=act_buf, rewards=rew, terminated=term,
                        truncated=trunc, log_probs=logp, values=val,
                        episode_returns=np.asarray(ep_returns, np.float32),
                        episode_lengths=np.asarray(ep_lengths, np.int64),
                        policy_version=self.policy_version, actor_id=self.actor_id, seq=self.seq)
        self.seq += 1
        return frag

    def uniform_actions(self, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Actions drawn uniformly from the Box (an off-policy learner's warm-up), their log-density, zero values."""
        a = self._rng.uniform(self._low, self._high, (m, len(self._low))).astype(np.float32)
        lp = np.full(m, -np.log(self._high - self._low).sum(), np.float32)
        return a, lp, np.zeros(m, np.float32)

    def state(self) -> dict[str, Any]:
        """The stream's state as plain data: every env copy (:mod:`distirl.envs.snapshot`; a SnapshotError for an
        unsupported env), the current observations, the episode accumulators, ``seq``, ``steps`` and the numpy RNG.
        Not torch's generator, which ``policy.act`` draws from: it is process-wide, so its owner saves it."""
        return {"actor_id": self.actor_id, "envs": self.envs.state(), "obs": self.obs.copy(),
                "ep_return": self._ep_return.copy(), "ep_length": self._ep_length.copy(), "seq": self.seq,
                "steps": self.steps, "fail_at_step": self.fail_at_step, "rng": self._rng.bit_generator.state}

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state` output of a sampler with the same config; a ValueError when it does not fit."""
        if int(state["actor_id"]) != self.actor_id:
            raise ValueError(f"sampler state of actor {state['actor_id']}, this is actor {self.actor_id}")
        self.envs.load_state(state["envs"], state["obs"])
        self.obs = np.array(state["obs"], np.float32)
        self._ep_return = np.array(state["ep_return"], np.float64)
        self._ep_length = np.array(state["ep_length"], np.int64)
        self.seq, self.steps, self.fail_at_step = int(state["seq"]), int(state["steps"]), int(state["fail_at_step"])
        self._rng.bit_generator.state = state["rng"]

    def close(self) -> None:
        """Close the environments."""
        self.envs.close()
