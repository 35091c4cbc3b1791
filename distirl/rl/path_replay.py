"""A replay of recent paths for PCL: each path is one env's T contiguous steps of a rollout fragment, kept whole so
that sub-trajectories can be cut from it (a ring over preallocated arrays)."""
from __future__ import annotations

from typing import Any

import numpy as np

from distirl.rl.pcl import PATH_FIELDS
from distirl.types import Fragment


def fragment_paths(fragment: Fragment) -> dict[str, np.ndarray]:
    """The fragment's M paths, time-major (T, M, ...) as it holds them, by :data:`~distirl.rl.pcl.PATH_FIELDS`."""
    return {f: getattr(fragment, f) for f in PATH_FIELDS}


class PathReplay:
    """The last ``capacity`` paths of ``length`` steps; sampled uniformly without replacement.

    Arrays are path-major, ``obs`` (capacity, T, obs_dim); :meth:`sample` returns time-major ones, (T, n, ...)."""

    def __init__(self, capacity: int, length: int, obs_dim: int) -> None:
        if capacity < 1 or length < 1:
            raise ValueError(f"path replay needs capacity >= 1 and length >= 1, got {capacity}, {length}")
        self.capacity, self.length = capacity, length
        T = length
        self.arrays = {"obs": np.zeros((capacity, T, obs_dim), np.float32),
                       "next_obs": np.zeros((capacity, T, obs_dim), np.float32),
                       "actions": np.zeros((capacity, T), np.int64), "rewards": np.zeros((capacity, T), np.float32),
                       "terminated": np.zeros((capacity, T), bool), "truncated": np.zeros((capacity, T), bool)}
        self.size = 0
        self.cursor = 0
        self.added = 0

    def __len__(self) -> int:
        return self.size

    def add(self, paths: dict[str, np.ndarray]) -> None:
        """Append the N time-major (T, N, ...) paths of ``paths``, overwriting the oldest when full."""
        rows = {f: np.swapaxes(np.asarray(paths[f]), 0, 1) for f in PATH_FIELDS}
        n = len(rows["rewards"])
        if rows["rewards"].shape[1] != self.length:
            raise ValueError(f"paths of {rows['rewards'].shape[1]} steps, the replay holds paths of {self.length}")
        if n > self.capacity:
            rows = {f: v[-self.capacity:] for f, v in rows.items()}
            self.added += n - self.capacity
            n = self.capacity
        idx = (self.cursor + np.arange(n)) % self.capacity
        for f, v in rows.items():
            self.arrays[f][idx] = v
        self.cursor = int((self.cursor + n) % self.capacity)
        self.size = min(self.capacity, self.size + n)
        self.added += n

    def sample(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """``min(n, len(self))`` distinct paths drawn uniformly, time-major (T, n, ...)."""
        idx = rng.choice(self.size, size=min(n, self.size), replace=False)
        return {f: np.swapaxes(v[idx], 0, 1) for f, v in self.arrays.items()}

    def state(self) -> dict[str, Any]:
        """The stored paths oldest first, with the counter of paths ever added, for checkpoints."""
        order = (self.cursor - self.size + np.arange(self.size)) % self.capacity
        return {**{f: v[order] for f, v in self.arrays.items()}, "added": self.added}

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state` (into a replay of another capacity the newest ``capacity`` stay); a field of the
        wrong shape is a ValueError naming it."""
        for f, v in self.arrays.items():
            got = np.shape(state[f])
            if got[1:] != v.shape[1:] or np.asarray(state[f]).dtype != v.dtype:
                raise ValueError(f"path replay field '{f}' has shape {got} ({np.asarray(state[f]).dtype}), expected "
                                 f"(N, *{v.shape[1:]}) ({v.dtype})")
        self.size = self.cursor = 0
        if len(state["rewards"]):
            self.add({f: np.swapaxes(np.asarray(state[f]), 0, 1) for f in PATH_FIELDS})
        self.added = int(state["added"])


def restored_replay(state: dict[str, Any], capacity: int, obs_dim: int) -> PathReplay:
    """A replay of ``capacity`` paths holding a checkpoint's ``replay`` section (:meth:`PathReplay.state` with the
    paths' ``length``)."""
    replay = PathReplay(capacity, int(state["length"]), obs_dim)
    replay.load_state(state)
    return replay
