"""Fragments as the learner's flat data: the transitions a reward learner sees, and the policy batch with GAE
advantages from the current critic."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from distirl.data.demos import Transitions
from distirl.nets.collective import Collective, Solo, gather_rows
from distirl.nets.device import to_numpy
from distirl.nets.policy import ActorCritic
from distirl.rl.gae import gae
from distirl.types import Batch, Fragment


def reward_transitions(fragment: Fragment) -> Transitions:
    """A fragment's T * M transitions, flat, as a reward learner sees them (actions as sampled).

    ``done`` is ``terminated``: a time-limit truncation is not a terminal state. Training and
    relabelling both take their ``done`` from here, so they cannot disagree.
    """
    f, n = fragment, fragment.num_steps
    return Transitions(obs=f.obs.reshape(n, -1), actions=f.actions.reshape(n, *f.actions.shape[2:]),
                       next_obs=f.next_obs.reshape(n, -1), done=f.terminated.reshape(-1))


def fragments_to_batch(fragments: list[Fragment], policy: ActorCritic, gamma: float, lam: float,
                       rewards: Sequence[np.ndarray] | None = None, terminal_value: float | None = None,
                       collective: Collective = Solo()) -> Batch:
    """Flatten fragments into a batch with GAE advantages from the current critic.

    ``rewards``, when given, are each fragment's (T, M) rewards that replace the env's (IRL relabelling).
    ``terminal_value``, when given, is the value after a termination (an absorbing state's return), bootstrapped
    there instead of 0. In a learner group (``collective``) each member computes the critic's values of its share of
    the rows and all are gathered (:func:`~distirl.nets.collective.gather_rows`).
    """
    obs = np.concatenate([f.obs.reshape(f.num_steps, -1) for f in fragments])
    both = np.concatenate([obs, *(f.next_obs.reshape(f.num_steps, -1) for f in fragments)])
    with torch.no_grad():    # V(s) and V(s') in one pass
        values = gather_rows(lambda r: to_numpy(policy.value(policy.normalize(both[r]))), len(both), collective)
    v_all, nv_all = values[:len(obs)], values[len(obs):]
    advs, offset = [], 0
    for k, f in enumerate(fragments):
        t, m = f.rewards.shape
        v, nv = v_all[offset:offset + t * m].reshape(t, m), nv_all[offset:offset + t * m].reshape(t, m)
        offset += t * m
        terminated, truncated = f.terminated, f.truncated
        if terminal_value is not None:          # a termination enters the absorbing state: bootstrap its value
            nv = np.where(terminated, np.float32(terminal_value), nv)
            terminated, truncated = np.zeros_like(terminated), terminated | truncated
        reward = f.rewards if rewards is None else rewards[k]
        advs.append(gae(reward, v, nv, terminated, truncated, gamma, lam).reshape(-1))
    advantages = np.concatenate(advs)
    return Batch(obs=obs, actions=np.concatenate([f.actions.reshape(f.num_steps, *f.actions.shape[2:])
                                                  for f in fragments]),
                 log_probs=np.concatenate([f.log_probs.reshape(-1) for f in fragments]), advantages=advantages,
                 returns=(advantages + v_all).astype(np.float32), values=v_all.astype(np.float32))
