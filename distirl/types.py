"""Frozen data contracts that cross component boundaries.

Rollout arrays are time-major: ``T`` steps of ``M`` parallel environments. Tabular demonstrations
are index trajectories, ``(M, T)``: M trajectories of T steps. Shapes are checked on construction
and a mismatch names the field and both sizes.
"""
from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

FRAGMENT_ARRAYS = (
    "obs", "next_obs", "actions", "rewards", "terminated", "truncated",
    "log_probs", "values", "episode_returns", "episode_lengths",
)


class Rejection(ValueError):
    """Input from outside that is refused; ``reason`` is a short label the refusal is counted under."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def check_origin(error: type[Rejection], what: str, *, actor_id: int, num_actors: int, sender: int | None,
                 version: int, own_version: int, seq: int, last_seq: int | None, actor: str = "actor",
                 receiver: str = "receiver") -> None:
    """Raise ``error`` unless a message's header is admissible where it arrives: a known actor id (``0 ..
    num_actors - 1``) that is the authenticated ``sender``'s own (None: not authenticated), a policy ``version``
    not ahead of the receiver's ``own_version``, and a ``seq`` above the actor's ``last_seq``. ``what`` names the
    message ("a fragment", "an episode"), ``actor`` its senders ("actor", "worker") and ``receiver`` the side that
    checks ("learner", "driver") in the reasons."""
    if not 0 <= actor_id < num_actors:
        raise error("unknown_actor", f"actor id {actor_id}, known 0..{num_actors - 1}")
    if sender is not None and sender != actor_id:
        raise error("impersonation", f"sender {sender} sent {what} of {actor} {actor_id}")
    if version > own_version:
        raise error("future_version", f"policy version {version} is ahead of the {receiver}'s {own_version}")
    if last_seq is not None and seq <= last_seq:
        raise error("replayed_seq", f"{actor} {actor_id}: seq {seq} after {last_seq}")


class RejectionCounter(Counter):
    """Rejections counted by reason; the first of each reason is logged (as ``rejected <what> (...)``)."""

    def __init__(self, what: str, logger: logging.Logger) -> None:
        super().__init__()
        self.what, self.logger = what, logger

    def note(self, exc: Rejection) -> None:
        """Count ``exc`` under its reason."""
        if self[exc.reason] == 0:
            self.logger.warning("rejected %s (%s); further ones are only counted", self.what, exc)
        self[exc.reason] += 1


def _check(name: str, arr: np.ndarray, shape: tuple[int | None, ...], dtype: type | None = None) -> None:
    if not isinstance(arr, np.ndarray):
        raise TypeError(f"field '{name}' must be a numpy array, got {type(arr).__name__}")
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        want = tuple("?" if s is None else s for s in shape)
        raise ValueError(f"field '{name}' has shape {arr.shape}, expected {want}")
    if dtype is not None and arr.dtype != dtype:
        raise ValueError(f"field '{name}' has dtype {arr.dtype}, expected {np.dtype(dtype)}")


@dataclass(frozen=True)
class Fragment:
    """``T`` consecutive steps of ``M`` environments from one rollout worker and one policy version."""

    obs: np.ndarray
    """(T, M, obs_dim) float32: raw (unnormalised) observation before each step."""
    next_obs: np.ndarray
    """(T, M, obs_dim) float32: observation after each step; the true final one at episode ends."""
    actions: np.ndarray
    """(T, M, act_dim) float32 for Box spaces, (T, M) int64 for Discrete."""
    rewards: np.ndarray
    """(T, M) float32: environment reward of each step."""
    terminated: np.ndarray
    """(T, M) bool: the episode ended in a terminal state (no bootstrap)."""
    truncated: np.ndarray
    """(T, M) bool: the episode was cut by a time limit (bootstrap from ``next_obs``)."""
    log_probs: np.ndarray
    """(T, M) float32: log pi(a|s) of the behaviour policy."""
    values: np.ndarray
    """(T, M) float32: V(s) of the behaviour policy's critic."""
    episode_returns: np.ndarray
    """(K,) float32: undiscounted returns of the K episodes that ended in this fragment."""
    episode_lengths: np.ndarray
    """(K,) int64: lengths of those episodes."""
    policy_version: int
    """Version of the weights that produced these actions."""
    actor_id: int
    """Index of the rollout worker that sent the fragment."""
    seq: int
    """Per-worker sequence number, from 0."""

    def __post_init__(self) -> None:
        t, m = self.rewards.shape if self.rewards.ndim == 2 else (None, None)
        _check("rewards", self.rewards, (None, None), np.float32)
        _check("obs", self.obs, (t, m, None), np.float32)
        _check("next_obs", self.next_obs, self.obs.shape, np.float32)
        if self.actions.dtype == np.int64:
            _check("actions", self.actions, (t, m), np.int64)
        else:
            _check("actions", self.actions, (t, m, None), np.float32)
        for name in ("terminated", "truncated"):
            _check(name, getattr(self, name), (t, m), np.bool_)
        for name in ("log_probs", "values"):
            _check(name, getattr(self, name), (t, m), np.float32)
        _check("episode_returns", self.episode_returns, (None,), np.float32)
        _check("episode_lengths", self.episode_lengths, self.episode_returns.shape, np.int64)
        for name in ("policy_version", "actor_id", "seq"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ValueError(f"field '{name}' must be a non-negative integer, got {v!r}")

    @property
    def num_steps(self) -> int:
        """Environment steps in the fragment (T * M)."""
        return int(self.rewards.size)

    def arrays(self) -> dict[str, np.ndarray]:
        """The array fields by name, in wire order."""
        return {name: getattr(self, name) for name in FRAGMENT_ARRAYS}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], *, policy_version: int, actor_id: int,
                    seq: int) -> Fragment:
        """Build from a name -> array mapping (as decoded from the wire); names must match exactly."""
        missing = [n for n in FRAGMENT_ARRAYS if n not in arrays]
        extra = [n for n in arrays if n not in FRAGMENT_ARRAYS]
        if missing or extra:
            raise ValueError(f"fragment arrays: missing {missing}, unexpected {extra}")
        return cls(**{n: arrays[n] for n in FRAGMENT_ARRAYS}, policy_version=policy_version,
                   actor_id=actor_id, seq=seq)


@dataclass(frozen=True)
class Batch:
    """A flat training batch of N transitions with advantages, as the policy update consumes it."""

    obs: np.ndarray
    """(N, obs_dim) float32: raw observations."""
    actions: np.ndarray
    """(N, act_dim) float32 or (N,) int64."""
    log_probs: np.ndarray
    """(N,) float32: behaviour log-probabilities."""
    advantages: np.ndarray
    """(N,) float32: GAE advantages (not normalised)."""
    returns: np.ndarray
    """(N,) float32: value targets (advantages + values)."""
    values: np.ndarray
    """(N,) float32: critic values used for the advantages (for the clipped value loss)."""

    def __post_init__(self) -> None:
        n = self.log_probs.shape[0] if self.log_probs.ndim == 1 else None
        _check("log_probs", self.log_probs, (None,), np.float32)
        _check("obs", self.obs, (n, None), np.float32)
        if self.actions.dtype == np.int64:
            _check("actions", self.actions, (n,), np.int64)
        else:
            _check("actions", self.actions, (n, None), np.float32)
        for name in ("advantages", "returns", "values"):
            _check(name, getattr(self, name), (n,), np.float32)

    def __len__(self) -> int:
        return int(self.log_probs.shape[0])



@dataclass(frozen=True)
class TabularDemonstrations:
    """M expert trajectories of T steps on a finite MDP, as state and action indices."""

    states: np.ndarray
    """(M, T) int64: state index at each step."""
    actions: np.ndarray
    """(M, T) int64: action taken in ``states[:, t]``."""

    def __post_init__(self) -> None:
        for name in ("states", "actions"):
            arr = getattr(self, name)
            if not isinstance(arr, np.ndarray):
                raise TypeError(f"field '{name}' must be a numpy array, got {type(arr).__name__}")
            if not np.issubdtype(arr.dtype, np.integer):
                raise ValueError(f"field '{name}' must hold integer indices, got dtype {arr.dtype}")
        if self.states.ndim != 2 or self.states.shape != self.actions.shape:
            raise ValueError(f"fields 'states' {self.states.shape} and 'actions' {self.actions.shape} "
                             "must share one (M, T) shape")
        object.__setattr__(self, "states", self.states.astype(np.int64, copy=False))
        object.__setattr__(self, "actions", self.actions.astype(np.int64, copy=False))

    @property
    def n(self) -> int:
        """Number of trajectories M."""
        return int(self.states.shape[0])

    @property
    def length(self) -> int:
        """Steps per trajectory T."""
        return int(self.states.shape[1])
