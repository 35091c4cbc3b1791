"""Admission of model-based RL episodes: what the driver checks before an episode received from a rollout worker
reaches the model's data.

The transport has checked syntax; :func:`check_episode` checks meaning against what the driver knows: the env's
spaces and time limit, the planner's bounds and budget, finite values, a ``policy_version`` not ahead of the
driver's, the authenticated sender's own actor id, strictly increasing sequence numbers per worker, and a seed the
driver assigned to that worker and has not received yet. :class:`EpisodeGate` counts each rejection by reason;
nothing raises. The learner's fragment gate, :mod:`distirl.rl.admission`, is the same idea for fragments.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from distirl.planning.loop import Episode
from distirl.types import Rejection, RejectionCounter, check_origin

log = logging.getLogger(__name__)
_F32_MAX = float(np.finfo(np.float32).max)


@dataclass(frozen=True)
class ReceivedEpisode:
    """A decoded episode message: the episode and the header fields admission needs."""

    actor_id: int
    seq: int
    policy_version: int
    episode: Episode


class RejectedEpisode(Rejection):
    """An episode that is well-formed but not admissible."""


@dataclass(frozen=True)
class EpisodeSpec:
    """What an admissible episode looks like for one driver (its env, decision rate, planner and workers)."""

    obs_dim: int
    """Width of an observation (the observation space's)."""
    act_dim: int
    """Width of an action (the action space's)."""
    max_env_steps: int
    """The env's time limit (``max_episode_steps``)."""
    action_repeat: int
    """Env steps per decision."""
    num_workers: int
    """Worker ids 0 .. num_workers - 1 are known."""
    lower: tuple[float, ...]
    """The planner's lower action bounds (random actions are drawn within them too)."""
    upper: tuple[float, ...]
    """The planner's upper action bounds."""
    budget: int
    """Candidate evaluations per plan at most (``planner.budget``)."""

    def __post_init__(self) -> None:
        if min(self.obs_dim, self.act_dim, self.max_env_steps, self.action_repeat, self.num_workers,
               self.budget) < 1:
            raise ValueError(f"EpisodeSpec: every size must be >= 1, got {self}")
        if len(self.lower) != self.act_dim or len(self.upper) != self.act_dim:
            raise ValueError(f"EpisodeSpec: bounds of {len(self.lower)}, {len(self.upper)} dims for actions of "
                             f"{self.act_dim}")

    @classmethod
    def from_env(cls, env: Any, *, action_repeat: int, num_workers: int, lower: np.ndarray, upper: np.ndarray,
                 budget: int) -> EpisodeSpec:
        """The spec of ``env`` (a gymnasium env with Box spaces and a time limit)."""
        limit = getattr(env.spec, "max_episode_steps", None)
        if not limit:
            raise ValueError(f"{getattr(env.spec, 'id', env)}: rollout workers need an env with a time limit "
                             "(max_episode_steps), the bound of an admissible episode")
        return cls(obs_dim=int(np.prod(env.observation_space.shape)), act_dim=int(np.prod(env.action_space.shape)),
                   max_env_steps=int(limit), action_repeat=int(action_repeat), num_workers=int(num_workers),
                   lower=tuple(float(x) for x in np.ravel(lower)), upper=tuple(float(x) for x in np.ravel(upper)),
                   budget=int(budget))

    @property
    def max_decisions(self) -> int:
        """Most decision steps in an episode (a decision cut short by the time limit is not recorded)."""
        return -(-self.max_env_steps // self.action_repeat)

    def expected_bytes(self) -> int:
        """Bytes of the largest admissible episode's arrays."""
        t = self.max_decisions
        return 4 * ((t + 1) * self.obs_dim + t * self.act_dim)


def _finite_f32(x: float) -> bool:
    return math.isfinite(x) and abs(x) <= _F32_MAX


def check_episode(r: ReceivedEpisode, spec: EpisodeSpec, driver_version: int, last_seq: int | None,
                  sender: int | None = None, owed: set[int] | frozenset[int] = frozenset()) -> None:
    """Raise :class:`RejectedEpisode` unless ``r`` is admissible for ``spec`` at ``driver_version``, given the last
    admitted sequence number of its worker, the authenticated ``sender`` (None: unauthenticated transport) and the
    seeds ``owed`` by that worker (assigned to it and not received yet)."""
    ep = r.episode
    check_origin(RejectedEpisode, "an episode", actor_id=r.actor_id, num_actors=spec.num_workers, sender=sender,
                 version=r.policy_version, own_version=driver_version, seq=r.seq, last_seq=last_seq,
                 actor="worker", receiver="driver")
    if ep.obs.shape[1] != spec.obs_dim or ep.actions.shape[1] != spec.act_dim:
        raise RejectedEpisode("bad_shape", f"observations {ep.obs.shape[1]} and actions {ep.actions.shape[1]} wide, "
                                           f"the spaces' {spec.obs_dim} and {spec.act_dim}")
    t = int(ep.actions.shape[0])
    if t > spec.max_decisions:
        raise RejectedEpisode("too_long", f"{t} decisions, at most {spec.max_decisions} "
                                          f"({spec.max_env_steps} env steps / repeat {spec.action_repeat})")
    for name in ("obs", "actions"):
        if not np.isfinite(getattr(ep, name)).all():
            raise RejectedEpisode("not_finite", f"array '{name}' holds NaN or inf")
    for name in ("ret", "plan_ms"):
        if not _finite_f32(getattr(ep, name)):
            raise RejectedEpisode("not_finite", f"meta field '{name}' is {getattr(ep, name)!r}")
    if t:
        lo, hi = np.asarray(spec.lower, np.float32), np.asarray(spec.upper, np.float32)
        tol = np.float32(1e-5) * np.maximum(np.maximum(np.abs(lo), np.abs(hi)), np.float32(1.0))
        if (ep.actions < lo - tol).any() or (ep.actions > hi + tol).any():
            raise RejectedEpisode("bad_action", f"actions outside the bounds [{spec.lower}, {spec.upper}]")
    rep = spec.action_repeat
    fewest, most = max(1, (t - 1) * rep + 1), min(spec.max_env_steps, (t + 1) * rep - 1)
    if not fewest <= ep.env_steps <= most:
        raise RejectedEpisode("bad_counts", f"{ep.env_steps} env steps for {t} decisions of {rep} "
                                            f"(admissible {fewest}..{most})")
    if ep.plans > t + 1 or ep.evaluations > ep.plans * spec.budget:
        raise RejectedEpisode("bad_counts", f"{ep.plans} plans, {ep.evaluations} evaluations for {t} decisions "
                                            f"at a budget of {spec.budget}")
    if ep.seed not in owed:
        raise RejectedEpisode("unassigned_seed", f"seed {ep.seed} is not one assigned to worker {r.actor_id} and "
                                                 "still awaited")


class EpisodeGate:
    """Applies :func:`check_episode` to every episode, keeps each worker's last sequence number and the seeds it
    owes, and counts rejections by reason (logging the first of each reason)."""

    def __init__(self, spec: EpisodeSpec) -> None:
        self.spec = spec
        self.last_seq: dict[int, int] = {}
        self.owed: dict[int, set[int]] = {i: set() for i in range(spec.num_workers)}
        self.rejected = RejectionCounter("an episode", log)
        self.admitted = 0

    def assign(self, worker: int, seeds: list[int]) -> None:
        """Worker ``worker`` was asked for ``seeds``; each is admitted from it once."""
        self.owed[worker].update(int(s) for s in seeds)

    def admit(self, r: ReceivedEpisode, driver_version: int, sender: int | None = None) -> bool:
        """True when ``r`` (from the authenticated ``sender``, if known) may reach the driver; otherwise it is
        counted and dropped."""
        try:
            check_episode(r, self.spec, driver_version, self.last_seq.get(r.actor_id), sender,
                          self.owed.get(r.actor_id, frozenset()))
        except RejectedEpisode as exc:
            self.rejected.note(exc)
            return False
        self.last_seq[r.actor_id] = r.seq
        self.owed[r.actor_id].discard(r.episode.seed)
        self.admitted += 1
        return True
