"""Behaviour log-probabilities checked at admission: an on-policy fragment's ``log_probs`` must be
log pi_v(a|s), the probability of its own actions under the policy version v it claims.

PPO's ratio pi(a|s) / pi_old(a|s) and TRPO's surrogate take pi_old from the fragment, so a sender holding a worker's
keys could otherwise steer or stall every update with log-probabilities of its choosing (a claimed -1e3 makes the
ratio overflow and the update roll back). The learner keeps the weights of the versions a fragment may still claim
(the current one and ``learner.max_policy_lag`` before it), recomputes the fragment's log-probabilities under its
version and rejects it (``log_prob_mismatch``) when any step differs by more than
``tolerance * (1 + |log pi_v(a|s)|)``. An honest worker computes the same function of the same weights; the two
differ by float32 rounding only (about 1e-6 for Hopper's Gaussian policy, 6e-8 for CartPole's categorical one).
"""
from __future__ import annotations

import copy

import numpy as np
import torch

from distirl.nets.device import to_numpy
from distirl.nets.policy import ActorCritic
from distirl.rl.admission import RejectedFragment
from distirl.types import Fragment

Weights = dict[str, np.ndarray]

MAX_KEPT_VERSIONS = 32
"""Versions kept before the newest, whatever the policy lag: a fragment further behind yet within
``learner.max_policy_lag`` is rejected (``version_unknown``), so memory stays bounded under any lag."""


def log_prob_excess(claimed: np.ndarray, recomputed: np.ndarray, tolerance: float) -> np.ndarray:
    """Per step, how far ``claimed`` is from ``recomputed`` beyond the allowed ``tolerance * (1 + |recomputed|)``;
    a positive entry is a step out of tolerance."""
    recomputed = np.asarray(recomputed, np.float64)
    return np.abs(np.asarray(claimed, np.float64) - recomputed) - tolerance * (1.0 + np.abs(recomputed))


def fragment_log_probs(policy: ActorCritic, fragment: Fragment) -> np.ndarray:
    """log pi(a|s) of the fragment's own actions under ``policy``, shaped as ``fragment.log_probs``."""
    n = fragment.num_steps
    with torch.no_grad():
        x = policy.normalize(fragment.obs.reshape(n, -1))
        actions = torch.as_tensor(fragment.actions.reshape(n, *fragment.actions.shape[2:]), device=policy.device)
        lp, _ = policy.log_prob_entropy(x, actions)
    return to_numpy(lp).reshape(fragment.log_probs.shape)


class BehaviourAudit:
    """The policy weights of the versions a fragment may claim, and the check of its log-probabilities.

    :meth:`record` after every new version (it keeps that version and up to ``max_lag`` before it, at most
    :data:`MAX_KEPT_VERSIONS`); :meth:`check` as an admission check. The live ``policy`` answers for the newest
    version; a copy is loaded for an older one.
    """

    def __init__(self, policy: ActorCritic, version: int, max_lag: int, tolerance: float) -> None:
        if max_lag < 0 or not tolerance > 0:
            raise ValueError(f"BehaviourAudit: max_lag {max_lag} >= 0 and tolerance {tolerance} > 0 are required")
        self.policy, self.max_lag, self.tolerance = policy, max_lag, tolerance
        self.keep = min(max_lag, MAX_KEPT_VERSIONS)
        self.versions: dict[int, Weights] = {}
        self.newest = version
        self._shadow: ActorCritic | None = None
        self._shadow_version: int | None = None
        self.reset(version)

    def reset(self, version: int) -> None:
        """Forget every earlier version: the live policy is ``version`` (after a checkpoint was loaded, whose
        earlier versions this process never held)."""
        self.versions.clear()
        self._shadow_version = None
        self.record(version)

    def record(self, version: int) -> None:
        """The live policy's weights are now those of ``version``."""
        self.versions[version] = self.policy.get_weights()
        for v in [v for v in self.versions if v < version - self.keep]:
            del self.versions[v]
        self.newest = version

    def policy_of(self, version: int) -> ActorCritic | None:
        """The policy of ``version`` (the live one for the newest), or None when it is not kept."""
        if version == self.newest:
            return self.policy
        weights = self.versions.get(version)
        if weights is None:
            return None
        if self._shadow is None:
            self._shadow = copy.deepcopy(self.policy)
        if self._shadow_version != version:
            self._shadow.set_weights(weights)
            self._shadow_version = version
        return self._shadow

    def check(self, fragment: Fragment) -> None:
        """Raise :class:`~distirl.rl.admission.RejectedFragment` unless the fragment's log-probabilities are its
        version's within tolerance. A version beyond the policy lag is let through: the learner drops it as stale."""
        v = fragment.policy_version
        if v < self.newest - self.max_lag:
            return
        policy = self.policy_of(v)
        if policy is None:
            raise RejectedFragment("version_unknown", f"policy version {v} is not one this learner holds "
                                                      f"(it holds {sorted(self.versions)})")
        if not fragment.num_steps:
            return
        excess = log_prob_excess(fragment.log_probs, fragment_log_probs(policy, fragment), self.tolerance)
        worst = int(np.argmax(excess))
        if excess.flat[worst] > 0:
            t, m = np.unravel_index(worst, excess.shape)
            raise RejectedFragment("log_prob_mismatch", f"field 'log_probs' at step {t}, env {m}: "
                                                        f"{float(fragment.log_probs[t, m]):.6g} is not the log-"
                                                        f"probability of its action under policy version {v}")
