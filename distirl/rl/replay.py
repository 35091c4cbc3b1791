"""A uniform replay buffer of flat transitions (a ring over preallocated arrays)."""
from __future__ import annotations

from typing import Any

import numpy as np

FIELDS = ("obs", "actions", "rewards", "next_obs", "terminated")


class ReplayBuffer:
    """The last ``capacity`` transitions ``(s, a, r, s', terminated)``; sampled uniformly with replacement.

    ``terminated`` is the no-bootstrap flag: a time-limit truncation is stored as not terminated, so the
    critic bootstraps from the true next observation there."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int) -> None:
        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.actions = np.zeros((capacity, act_dim), np.float32)
        self.rewards = np.zeros(capacity, np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.terminated = np.zeros(capacity, np.float32)
        self.size = 0
        self.cursor = 0
        self.added = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray,
            terminated: np.ndarray) -> None:
        """Append N transitions (arrays with a leading N axis), overwriting the oldest when full."""
        n = len(rewards)
        if n > self.capacity:   # only the newest ``capacity`` survive anyway
            obs, actions, rewards, next_obs, terminated = (x[-self.capacity:] for x in
                                                           (obs, actions, rewards, next_obs, terminated))
            self.added += n - self.capacity
            n = self.capacity
        idx = (self.cursor + np.arange(n)) % self.capacity
        self.obs[idx], self.actions[idx], self.rewards[idx] = obs, actions, rewards
        self.next_obs[idx], self.terminated[idx] = next_obs, terminated
        self.cursor = int((self.cursor + n) % self.capacity)
        self.size = min(self.capacity, self.size + n)
        self.added += n

    def sample(self, n: int, rng: np.random.Generator, newest: int = 0) -> dict[str, np.ndarray]:
        """``n`` transitions drawn uniformly with replacement, by field name (plus their indices ``index``); from
        the ``newest`` most recently added ones only when 0 < ``newest`` < the rows held."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        if 0 < newest < self.size:
            idx = (self.cursor - 1 - rng.integers(0, newest, n)) % self.capacity
        else:
            idx = rng.integers(0, self.size, n)
        out = {f: getattr(self, f)[idx] for f in FIELDS}
        out["index"] = idx
        return out

    def state(self) -> dict[str, Any]:
        """The stored rows as laid out in the ring (so sampled indices mean the same rows after a restore), the
        write cursor and the counters, for checkpoints."""
        return {**{f: getattr(self, f)[:self.size] for f in FIELDS}, "cursor": self.cursor, "added": self.added}

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state`; a field of the wrong width is a ValueError naming it. Into a buffer of another
        capacity the rows are replayed oldest first (the newest ``capacity`` stay)."""
        for f in FIELDS:
            want = getattr(self, f).shape[1:]
            if tuple(np.shape(state[f])[1:]) != want:
                raise ValueError(f"replay buffer field '{f}' has shape {np.shape(state[f])}, expected (N, *{want})")
        n, cursor = len(state["rewards"]), int(state["cursor"])
        same_layout = (n == self.capacity and 0 <= cursor < n) or (n < self.capacity and cursor == n)
        if same_layout:
            for f in FIELDS:
                getattr(self, f)[:n] = state[f]
            self.size, self.cursor = n, cursor % self.capacity
        else:                   # a full ring of another capacity: oldest row first, from the cursor
            order = (cursor + np.arange(n)) % max(n, 1)
            self.size = self.cursor = 0
            self.add(*(np.asarray(state[f])[order] for f in FIELDS))
        self.added = int(state["added"])
