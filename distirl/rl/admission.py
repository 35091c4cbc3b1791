"""The learner's admission gate: a decoded fragment (syntax checked by the transport) is checked for meaning
against what the learner knows before it reaches a normaliser, a reward learner or an update.

Checks: widths and dtypes against the environment's spaces, the configured fragment shape, finite values
everywhere and magnitudes within :attr:`FragmentSpec.max_abs` (``out_of_range``), discrete actions in range, a
``policy_version`` not ahead of the learner's, a known actor id that is the authenticated sender's own, and strictly
increasing sequence numbers per actor (replays and duplicates are dropped); then the learner's own check, where it
gives one (an on-policy learner's :class:`~distirl.rl.behaviour.BehaviourAudit` of the log-probabilities). Each
rejection is counted by reason; nothing raises.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from distirl.types import Fragment, Rejection, RejectionCounter, check_origin

log = logging.getLogger(__name__)

FLOAT32_MAX = float(np.finfo(np.float32).max)

SEQ_STRIDE = 1 << 32
"""Sequence numbers of a worker's k-th incarnation start at ``k * SEQ_STRIDE``, so a restarted worker's new
fragments stay above anything its earlier incarnation sent."""


class RejectedFragment(Rejection):
    """A fragment that is well-formed but not admissible."""


@dataclass(frozen=True)
class FragmentSpec:
    """What an admissible fragment looks like for one learner."""

    obs_shape: tuple[int, ...]
    """Per-step observation shape (the observation space's)."""
    action_shape: tuple[int, ...]
    """Per-step action shape: ``(act_dim,)`` for Box, ``()`` for Discrete."""
    num_actions: int
    """Discrete actions: their count; 0 for Box spaces."""
    num_envs: int
    """M, environments per worker."""
    fragment_length: int
    """T, steps per fragment."""
    num_actors: int
    """Actor ids 0 .. num_actors - 1 are known."""
    max_abs: float = 1e6
    """Largest admissible magnitude of any observation, Box action, reward, log-probability or value. The envs of
    ``configs/`` stay below about 1e3 in all of them (MuJoCo observations: tens, velocities included; rewards: tens
    per step, Pendulum's down to -16; Gaussian and squashed log-probabilities: hundreds at most; values: returns
    discounted, a few thousand), so 1e6 leaves three orders of magnitude to any honest worker while a fragment
    can no longer carry 3e38. What the learner sums over admitted data stays within float32 with it: GAE and
    returns are at most ``fragment_length * 3 * max_abs`` in magnitude (checked below), the observation statistics
    are float64. A log-probability of -1e6 still overflows PPO's ratio exp(log pi - log pi_old) in float32; such an
    update is rolled back (:mod:`distirl.rl.rollback`)."""
    max_abs_return: float = 1e9
    """Largest admissible magnitude of an episode return: a whole episode's rewards, so larger than ``max_abs``
    (1e6 per step over 1000 steps, or 1e5 over the 10000-step episodes of the Quanser configs; HalfCheetah's
    experts reach about 1.2e4). Only averaged for ``train_return`` (in float64)."""

    def __post_init__(self) -> None:
        if min(self.num_envs, self.fragment_length, self.num_actors) < 1:
            raise ValueError(f"FragmentSpec: num_envs {self.num_envs}, fragment_length {self.fragment_length} and "
                             f"num_actors {self.num_actors} must be >= 1")
        if not 0 < self.max_abs <= self.max_abs_return < np.inf:
            raise ValueError(f"FragmentSpec: 0 < max_abs ({self.max_abs}) <= max_abs_return "
                             f"({self.max_abs_return}) < inf is required")
        # |delta_t| <= |r_t| + |V(s'_t)| + |V(s_t)| and |A_t| <= sum over the rest of the fragment of |delta|
        if self.fragment_length * 3 * self.max_abs >= FLOAT32_MAX / 1e3:
            raise ValueError(f"FragmentSpec: fragment_length {self.fragment_length} * 3 * max_abs {self.max_abs} "
                             f"leaves GAE too close to float32's largest value {FLOAT32_MAX:.3g}")

    def expected_bytes(self) -> int:
        """Bytes of one admissible fragment's arrays (the episode arrays at one episode per env step at most)."""
        t, m = self.fragment_length, self.num_envs
        obs = int(np.prod(self.obs_shape)) * 4
        act = 8 if self.num_actions else int(np.prod(self.action_shape)) * 4
        return t * m * (2 * obs + act + 4 + 2 + 4 + 4) + t * m * (4 + 8)


def check_fragment(f: Fragment, spec: FragmentSpec, learner_version: int, last_seq: int | None,
                   sender: int | None = None) -> None:
    """Raise :class:`RejectedFragment` unless ``f`` is admissible for ``spec`` at ``learner_version``, given the
    last admitted sequence number of its actor and, where the transport authenticated it, the ``sender``."""
    check_origin(RejectedFragment, "a fragment", actor_id=f.actor_id, num_actors=spec.num_actors, sender=sender,
                 version=f.policy_version, own_version=learner_version, seq=f.seq, last_seq=last_seq,
                 receiver="learner")
    want = (spec.fragment_length, spec.num_envs)
    if f.rewards.shape != want:
        raise RejectedFragment("bad_shape", f"fragment of {f.rewards.shape} steps x envs, configured {want}")
    if f.obs.shape[2:] != spec.obs_shape:
        raise RejectedFragment("bad_shape", f"observations of shape {f.obs.shape[2:]}, the space's {spec.obs_shape}")
    discrete = f.actions.dtype == np.int64
    if discrete != bool(spec.num_actions) or f.actions.shape[2:] != spec.action_shape:
        raise RejectedFragment("bad_action", f"actions {f.actions.dtype}{f.actions.shape[2:]}, the space's "
                                             f"{'int64' if spec.num_actions else 'float32'}{spec.action_shape}")
    if discrete and f.actions.size and (f.actions.min() < 0 or f.actions.max() >= spec.num_actions):
        raise RejectedFragment("bad_action", f"discrete actions outside 0..{spec.num_actions - 1}")
    for name in ("obs", "next_obs", "rewards", "log_probs", "values", "episode_returns") + (
            () if discrete else ("actions",)):
        x = getattr(f, name)
        if not x.size:
            continue
        hi, lo = float(x.max()), float(x.min())        # NaN when any element is NaN
        if not (np.isfinite(hi) and np.isfinite(lo)):
            raise RejectedFragment("not_finite", f"field '{name}' holds NaN or inf")
        top = max(hi, -lo)
        bound = spec.max_abs_return if name == "episode_returns" else spec.max_abs
        if top > bound:
            raise RejectedFragment("out_of_range", f"field '{name}' holds a magnitude of {top:.3g}, above {bound:.3g}")
    if f.episode_lengths.size and (f.episode_lengths.min() < 1 or f.episode_lengths.size > f.num_steps):
        raise RejectedFragment("bad_episodes", f"{f.episode_lengths.size} episode lengths, smallest "
                                               f"{f.episode_lengths.min()}")


class AdmissionGate:
    """Applies :func:`check_fragment`, then ``check`` (the learner's, raising :class:`RejectedFragment`), to every
    fragment, keeps each actor's last sequence number and when it was last heard from, and counts rejections by
    reason (logging the first of each reason)."""

    def __init__(self, spec: FragmentSpec, check: Callable[[Fragment], None] | None = None) -> None:
        self.spec = spec
        self.check = check
        self.last_seq: dict[int, int] = {}
        self.last_seen: dict[int, float] = {}
        self.rejected = RejectionCounter("a fragment", log)
        self.admitted = 0

    def admit(self, fragment: Fragment, learner_version: int, sender: int | None = None) -> bool:
        """True when ``fragment`` (from the authenticated ``sender``, if known) may train the learner now; otherwise
        it is counted and dropped."""
        try:
            check_fragment(fragment, self.spec, learner_version, self.last_seq.get(fragment.actor_id), sender)
            if self.check is not None:
                self.check(fragment)
        except RejectedFragment as exc:
            self.rejected.note(exc)
            return False
        self.last_seq[fragment.actor_id] = fragment.seq
        self.last_seen[fragment.actor_id] = time.monotonic()
        self.admitted += 1
        return True

    def silent_actors(self, for_s: float) -> list[int]:
        """Known actors with nothing admitted in the last ``for_s`` seconds (or ever)."""
        now = time.monotonic()
        return [i for i in range(self.spec.num_actors) if now - self.last_seen.get(i, -np.inf) > for_s]

    @property
    def num_rejected(self) -> int:
        """Fragments rejected so far, all reasons together."""
        return sum(self.rejected.values())


def rejection_counters(wire: Mapping[str, int], admission: Mapping[str, int], refused: int = 0) -> dict[str, int]:
    """Metrics of what was kept out: ``dropped_messages`` (wire and admission together), one
    ``rejected_<reason>`` per reason, and ``refused_handshakes`` (peers without the run's keys)."""
    out = {"dropped_messages": int(sum(wire.values()) + sum(admission.values())), "refused_handshakes": int(refused)}
    for counts in (wire, admission):
        for reason, n in counts.items():
            out[f"rejected_{reason}"] = out.get(f"rejected_{reason}", 0) + int(n)
    return out
