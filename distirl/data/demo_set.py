"""Expert demonstrations in memory: the validated :class:`DemoSet` of trajectories (the fields of the file format,
:mod:`distirl.data.demo_files`), the flat :class:`Transitions` that reward learners consume, and the checks that name
the source, the field and the row of a fault."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

MAX_ABS_OBS = 1e6
"""Largest observation magnitude a demonstration file may hold: beyond it the file is corrupt (or its env is not one
this project learns from), and normalising by such values turns behavioural cloning's loss into NaN."""
ACTION_TOLERANCE = 1e-5
"""Box actions may exceed the action space's bounds by this much times max(1, |bound|): the recorder stores the
policy's action clipped to the bounds in float32, so a valid file never goes past them by more than rounding."""
NUMERIC_META = ("expert_return", "random_return")
"""Meta keys that must hold finite numbers when present (``random_return`` may be null: not known)."""



class DemoError(ValueError):
    """A malformed or mismatched demonstration file; the message names the file and the field."""


@dataclass(frozen=True)
class Transitions:
    """B flat transitions, as reward learners consume them (policy batches and expert data alike)."""

    obs: np.ndarray
    """(B, obs_dim) float32: raw observations."""
    actions: np.ndarray
    """(B, act_dim) float32, or (B,) int64."""
    next_obs: np.ndarray
    """(B, obs_dim) float32: the true next observations."""
    done: np.ndarray
    """(B,) bool: the transition ended the episode in a terminal state."""
    log_probs: np.ndarray | None = None
    """(B,) float32: log pi(a|s) under the current policy, for reward learners that need it (AIRL)."""

    def __post_init__(self) -> None:
        b = len(self.obs)
        for name in ("actions", "next_obs", "done") + (("log_probs",) if self.log_probs is not None else ()):
            if len(getattr(self, name)) != b:
                raise DemoError(f"transitions: field '{name}' has {len(getattr(self, name))} rows, 'obs' has {b}")
        if self.next_obs.shape != self.obs.shape:
            raise DemoError(f"transitions: field 'next_obs' has shape {self.next_obs.shape}, 'obs' {self.obs.shape}")

    def __len__(self) -> int:
        return int(len(self.obs))

    def take(self, idx: np.ndarray) -> Transitions:
        """The rows ``idx``."""
        lp = None if self.log_probs is None else self.log_probs[idx]
        return Transitions(self.obs[idx], self.actions[idx], self.next_obs[idx], self.done[idx], lp)


@dataclass(frozen=True)
class DemoSet:
    """K expert trajectories stored flat (the fields of the file format, :mod:`distirl.data.demo_files`)."""

    obs: np.ndarray
    """(N + K, obs_dim) float32: T_k + 1 observations per trajectory."""
    actions: np.ndarray
    """(N, act_dim) float32, or (N,) int64 for Discrete actions."""
    rewards: np.ndarray
    """(N,) float32: true rewards."""
    lengths: np.ndarray
    """(K,) int64: trajectory lengths T_k >= 1."""
    terminated: np.ndarray
    """(K,) bool: trajectory ended in a terminal state."""
    truncated: np.ndarray
    """(K,) bool: trajectory was cut by a time limit."""
    meta: dict[str, Any] = field(default_factory=dict)
    """env_id, observation_space, action_space, expert_return, random_return, command, created."""
    source: str = "<memory>"
    """Where the set came from (named in error messages)."""

    def __post_init__(self) -> None:
        src = self.source

        def need(name: str, ok: bool, what: str) -> None:
            if not ok:
                raise DemoError(f"{src}: field '{name}' {what}")

        for name, dtypes in (("obs", (np.float32,)), ("actions", (np.float32, np.int64)), ("rewards", (np.float32,)),
                             ("lengths", (np.int64,)), ("terminated", (np.bool_,)), ("truncated", (np.bool_,))):
            arr = getattr(self, name)
            need(name, isinstance(arr, np.ndarray), f"must be a numpy array, got {type(arr).__name__}")
            need(name, arr.dtype in [np.dtype(d) for d in dtypes],
                 f"has dtype {arr.dtype}, expected {' or '.join(np.dtype(d).name for d in dtypes)}")
        k = len(self.lengths)
        need("lengths", self.lengths.ndim == 1 and k > 0, f"is empty or not 1-D (shape {self.lengths.shape}): "
             "a demonstration file needs at least one trajectory")
        bad = np.flatnonzero(self.lengths < 1)
        need("lengths", len(bad) == 0, f"has a trajectory of length < 1 at index {bad[:1].tolist()}")
        n = int(self.lengths.sum())
        need("obs", self.obs.ndim == 2 and self.obs.shape[0] == n + k,
             f"has shape {self.obs.shape}, expected ({n + k}, obs_dim): sum(lengths) + one final obs per trajectory")
        need("actions", self.actions.shape[:1] == (n,) and self.actions.ndim in (1, 2),
             f"has shape {self.actions.shape}, expected ({n}, ...) = sum(lengths)")
        need("rewards", self.rewards.shape == (n,), f"has shape {self.rewards.shape}, expected ({n},)")
        for name in ("terminated", "truncated"):
            need(name, getattr(self, name).shape == (k,), f"has shape {getattr(self, name).shape}, expected ({k},)")
        for name in ("obs", "actions", "rewards"):
            arr = getattr(self, name)
            if arr.dtype.kind == "f":
                finite = np.isfinite(arr).reshape(len(arr), -1).all(1)
                rows = np.flatnonzero(~finite)
                if len(rows):
                    need(name, False, f"contains NaN or inf at row {self.where(name, int(rows[0]))}")
        huge = np.abs(self.obs).reshape(len(self.obs), -1).max(1, initial=0.0) > MAX_ABS_OBS
        if huge.any():
            r = int(np.flatnonzero(huge)[0])
            v = self.obs[r].reshape(-1)[np.argmax(np.abs(self.obs[r]).reshape(-1))]
            need("obs", False, f"has {float(v):.6g} at row {self.where('obs', r)}: observations beyond "
                 f"+-{MAX_ABS_OBS:g} are not sane (a corrupt file, or another env's data)")
        check_meta(self.meta, src)

    def where(self, name: str, row: int) -> str:
        """``row (trajectory k, step t)`` of a row of field ``name`` (obs rows count T_k + 1 per trajectory)."""
        per = self.lengths + 1 if name == "obs" else self.lengths
        k = int(np.searchsorted(np.cumsum(per), row, side="right"))
        return f"{row} (trajectory {k}, step {row - int(per[:k].sum())})"

    @property
    def num_trajectories(self) -> int:
        """K."""
        return int(len(self.lengths))

    @property
    def num_transitions(self) -> int:
        """N = sum T_k."""
        return int(self.lengths.sum())

    @property
    def env_id(self) -> str:
        """The gymnasium id the set was recorded on ('' if unknown)."""
        return str(self.meta.get("env_id", ""))

    def returns(self) -> np.ndarray:
        """(K,) undiscounted true return of each trajectory."""
        return np.add.reduceat(self.rewards.astype(np.float64), np.r_[0, np.cumsum(self.lengths)[:-1]])

    def transitions(self, subsample: int = 1, seed: int = 0) -> Transitions:
        """The transitions flat; ``done`` marks the last step of trajectories that terminated. ``subsample`` k > 1
        keeps every k-th transition of each trajectory from a random start in [0, k) (the GAIL paper's protocol,
        which Kostrikov et al. follow with k = 20), the starts drawn from ``seed``."""
        if subsample < 1:
            raise DemoError(f"{self.source}: subsample must be >= 1, got {subsample}")
        starts = np.r_[0, np.cumsum(self.lengths + 1)[:-1]]
        idx = np.concatenate([s + np.arange(t) for s, t in zip(starts, self.lengths)])
        done = np.zeros(self.num_transitions, bool)
        ends = np.cumsum(self.lengths) - 1
        done[ends] = self.terminated
        if subsample == 1:
            return Transitions(self.obs[idx], self.actions, self.obs[idx + 1], done)
        rng = np.random.default_rng(seed)
        firsts = np.r_[0, np.cumsum(self.lengths)[:-1]]
        keep = np.concatenate([f + np.arange(int(rng.integers(subsample)), t, subsample)
                               for f, t in zip(firsts, self.lengths)])
        return Transitions(self.obs[idx[keep]], self.actions[keep], self.obs[idx[keep] + 1], done[keep])

    def head(self, k: int) -> DemoSet:
        """The first ``k`` trajectories (all of them when k exceeds K)."""
        k = min(int(k), self.num_trajectories)
        if k < 1:
            raise DemoError(f"{self.source}: asked for {k} trajectories; at least 1 is needed")
        n = int(self.lengths[:k].sum())
        return DemoSet(obs=self.obs[:n + k], actions=self.actions[:n], rewards=self.rewards[:n],
                       lengths=self.lengths[:k], terminated=self.terminated[:k], truncated=self.truncated[:k],
                       meta=dict(self.meta, expert_return=float(self.returns()[:k].mean())), source=self.source)

    def check_action_bounds(self, act_space: gym.spaces.Box, where: str = "the env") -> None:
        """Raise a DemoError naming the field, the first bad row and its trajectory when a Box action lies outside
        ``act_space``'s bounds by more than :data:`ACTION_TOLERANCE` (relative to the bound, at least absolute)."""
        low, high = act_space.low.astype(np.float64), act_space.high.astype(np.float64)
        acts = self.actions.astype(np.float64)
        slack_low = ACTION_TOLERANCE * np.maximum(1.0, np.abs(np.where(np.isfinite(low), low, 0.0)))
        slack_high = ACTION_TOLERANCE * np.maximum(1.0, np.abs(np.where(np.isfinite(high), high, 0.0)))
        bad = ((acts < low - slack_low) | (acts > high + slack_high)).reshape(len(acts), -1)
        rows = np.flatnonzero(bad.any(1))
        if len(rows):
            r = int(rows[0])
            j = int(np.flatnonzero(bad[r])[0])
            raise DemoError(f"{self.source}: field 'actions' has {float(acts.reshape(len(acts), -1)[r, j]):.6g} "
                            f"(component {j}) at row {self.where('actions', r)}, outside the bounds "
                            f"[{low.reshape(-1)[j]:g}, {high.reshape(-1)[j]:g}] of {where}'s action space "
                            f"{act_space}")

    def check_spaces(self, obs_space: gym.Space, act_space: gym.Space, env_id: str = "") -> None:
        """Raise a DemoError naming the file, the field and both shapes when the env's spaces differ."""
        where = f"env {env_id}" if env_id else "the env"
        if not isinstance(obs_space, gym.spaces.Box) or self.obs.shape[1:] != obs_space.shape:
            raise DemoError(f"{self.source}: field 'obs' has per-step shape {self.obs.shape[1:]}, but {where} "
                            f"has observation space {obs_space} (demonstrations for another env?)")
        if isinstance(act_space, gym.spaces.Discrete):
            if self.actions.ndim != 1 or self.actions.dtype != np.int64:
                raise DemoError(f"{self.source}: field 'actions' has shape {self.actions.shape[1:]} "
                                f"{self.actions.dtype}, but {where} has discrete actions {act_space}")
            bad = np.flatnonzero((self.actions < 0) | (self.actions >= act_space.n))
            if len(bad):
                raise DemoError(f"{self.source}: field 'actions' has {self.actions[bad[0]]} at row "
                                f"{self.where('actions', int(bad[0]))}, outside {act_space}")
        elif not isinstance(act_space, gym.spaces.Box) or self.actions.shape[1:] != act_space.shape:
            raise DemoError(f"{self.source}: field 'actions' has per-step shape {self.actions.shape[1:]}, but "
                            f"{where} has action space {act_space} (demonstrations for another env?)")
        else:
            self.check_action_bounds(act_space, where)
        if env_id and self.env_id and self.env_id != env_id:
            raise DemoError(f"{self.source}: recorded on {self.env_id!r} (meta 'env_id'), but the config's env "
                            f"is {env_id!r}")


def check_meta(meta: Any, source: str) -> None:
    """Raise a DemoError naming ``source`` unless ``meta`` is a mapping whose known keys have usable types."""
    if not isinstance(meta, dict):
        raise DemoError(f"{source}: field 'meta' must be a JSON object, got {type(meta).__name__} ({meta!r:.80})")
    for key in NUMERIC_META:
        value = meta.get(key)
        if value is None and (key == "random_return" or key not in meta):
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                or not math.isfinite(float(value)):
            raise DemoError(f"{source}: meta '{key}' must be a finite number, got {value!r:.80}")
    for key in ("env_id", "command"):
        if key in meta and not isinstance(meta[key], str):
            raise DemoError(f"{source}: meta '{key}' must be a string, got {meta[key]!r:.80}")


def from_trajectories(trajs: list[dict[str, np.ndarray]], *, meta: dict[str, Any], source: str) -> DemoSet:
    """Build a set from per-trajectory dicts with obs (T+1), actions (T), rewards (T), terminated, truncated."""
    if not trajs:
        raise DemoError(f"{source}: no trajectories")
    acts = [np.asarray(t["actions"]) for t in trajs]
    discrete = all(a.dtype.kind in "iu" for a in acts) and acts[0].ndim == 1
    return DemoSet(obs=np.concatenate([np.asarray(t["obs"], np.float32) for t in trajs]),
                   actions=np.concatenate(acts).astype(np.int64 if discrete else np.float32),
                   rewards=np.concatenate([np.asarray(t["rewards"], np.float32) for t in trajs]),
                   lengths=np.array([len(a) for a in acts], np.int64),
                   terminated=np.array([bool(t["terminated"]) for t in trajs]),
                   truncated=np.array([bool(t["truncated"]) for t in trajs]), meta=meta, source=source)
