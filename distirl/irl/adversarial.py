"""The adversarial schedule shared by GAIL, VAIL and AIRL: discriminator passes per policy batch,
expert minibatch sampling, the stop rule, and reward relabelling (after the design of imitation's
``algorithms/adversarial/common.py``: the reward learner is apart from the RL algorithm).

Per policy batch, :meth:`AdversarialRewardLearner.update` runs ``disc_updates`` passes; a pass
walks the policy batch once in a random order, in minibatches, each paired with an equal number of
expert transitions drawn uniformly with replacement. The stop rule looks at the discriminator's
expert and policy accuracies. :meth:`AdversarialRewardLearner.reward` relabels transitions, optionally
divided by a running standard deviation.

``done`` means ``terminated`` (the transition ended in a terminal state; a time-limit truncation is
not one), both in the batches the discriminator trains on and in the transitions it relabels: the
caller builds both from the same flags.

A subclass supplies the discriminator: :meth:`train_step`, :meth:`evaluate`, :meth:`raw_reward` and
its network state.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from distirl.data.demos import Transitions
from distirl.nets.collective import Collective, Solo, gather_rows, my_rows, reduce_gradients
from distirl.nets.device import to_numpy

LogProbFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``log_prob(obs, actions) -> (B,)`` float32: log pi(a|s) under the current policy."""


@dataclass(frozen=True)
class AdversarialConfig:
    """Discriminator schedule per policy batch (the ``adversarial`` section of an imitation job)."""

    disc_updates: int = 1
    """Discriminator passes per policy batch, each one pass of minibatch steps over it; 0 never trains it."""
    stop_accuracy: float = 0.0
    """Stop training the discriminator once both its expert and policy accuracies exceed this
    (the seed's 0.8); 0 disables."""
    stop_permanent: bool = True
    """True: once stopped, never train it again (the seed's rule); False: skip only the batches
    that it already classifies above the threshold."""
    absorbing: bool = False
    """Absorbing states (:mod:`distirl.irl.absorbing`): terminal transitions lead to a learned absorbing state, so
    the reward applies after a termination too and no reward form gets a free survival bonus."""

    def __post_init__(self) -> None:
        if self.disc_updates < 0 or not 0.0 <= self.stop_accuracy <= 1.0:
            raise ValueError("adversarial.disc_updates >= 0 and adversarial.stop_accuracy in [0, 1] are required")


def minibatches(n_policy: int, n_expert: int, size: int, rng: np.random.Generator
                ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Pairs (policy index, expert index) covering the policy batch once; expert indices drawn at random.
    ``size`` 0 is the full batch."""
    size = size or n_policy
    order = rng.permutation(n_policy)
    for s in range(0, n_policy, size):
        idx = order[s:s + size]
        yield idx, rng.integers(0, n_expert, len(idx))


def discriminator_wins(metrics: dict[str, float], threshold: float) -> bool:
    """Both accuracies above ``threshold`` (the seed's stop condition)."""
    return metrics["expert_acc"] > threshold and metrics["policy_acc"] > threshold


def mean_metrics(steps: list[dict[str, float]]) -> dict[str, float]:
    """Per-key mean over the minibatch steps of one pass (keys in the first step's order)."""
    return {k: float(np.mean([s[k] for s in steps])) for k in steps[0]} if steps else {}


def with_log_probs(t: Transitions, log_prob: LogProbFn) -> Transitions:
    """``t`` with ``log_probs`` = log pi(a|s) of its own actions."""
    lp = np.asarray(log_prob(t.obs, t.actions), np.float32)
    return Transitions(t.obs, t.actions, t.next_obs, t.done, lp)


class RunningScale:
    """Running variance of a scalar stream (Welford); ``scale(r) = r / sqrt(var + eps)``."""

    def __init__(self) -> None:
        self.count, self.mean, self.m2 = 0, 0.0, 0.0

    def update(self, x: np.ndarray) -> None:
        """Fold in a batch of values."""
        for v in np.asarray(x, np.float64).reshape(-1)[:: max(1, len(x) // 4096)]:
            self.count += 1
            d = v - self.mean
            self.mean += d / self.count
            self.m2 += d * (v - self.mean)

    def std(self) -> float:
        """Running standard deviation (1 before any data)."""
        return float(np.sqrt(self.m2 / self.count)) if self.count > 1 else 1.0


class AdversarialRewardLearner(ABC):
    """A discriminator trained against expert data on each policy batch, and the reward it gives."""

    needs_log_probs: bool = False
    """True: :meth:`update` needs ``batch.log_probs`` and a ``log_prob`` function for the expert data."""
    collective: Collective = Solo()
    """The learner group this discriminator trains in (:meth:`join`); each member takes a share of every
    minibatch and the gradients are summed."""

    def __init__(self, *, expert: Transitions, schedule: AdversarialConfig, minibatch_size: int,
                 normalize_reward: bool, seed: int) -> None:
        if len(expert) == 0:
            raise ValueError("an adversarial reward learner needs at least one expert transition")
        self.expert, self.schedule = expert, schedule
        self.minibatch_size, self.normalize_reward = minibatch_size, normalize_reward
        self.rng = np.random.default_rng(seed)
        self.reward_scale = RunningScale()
        self.active = True          # False once the permanent stop rule has fired
        self.d_steps = 0            # gradient steps taken: the discriminator changes only with them
        self._expert_memo: tuple[Transitions, int, torch.Tensor] | None = None

    @abstractmethod
    def train_step(self, policy: Transitions, expert: Transitions, weight: float = 1.0) -> dict[str, float]:
        """One gradient step on a policy and an expert minibatch, of which this member holds the share ``weight``
        (:meth:`descend`); per-step metrics of the whole minibatch (``disc_loss`` first)."""

    @abstractmethod
    def evaluate(self, policy: Transitions, expert: Transitions) -> dict[str, float]:
        """Metrics of the current discriminator, ``expert_acc`` and ``policy_acc`` included."""

    @abstractmethod
    def raw_reward(self, obs: np.ndarray, act: np.ndarray, next_obs: np.ndarray, done: np.ndarray) -> np.ndarray:
        """Unnormalised reward of each transition (larger = more expert-like), (B,) float32."""

    @abstractmethod
    def network_state(self) -> dict[str, Any]:
        """Networks and optimiser state."""

    @abstractmethod
    def load_network_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`network_state`."""

    @abstractmethod
    def to(self, device: torch.device) -> None:
        """Move the networks and the input statistics to ``device`` (``learner.device``)."""

    def join(self, collective: Collective) -> None:
        """Train data-parallel in ``collective`` from now on (every member must hold the same state)."""
        self.collective = collective

    def descend(self, loss: torch.Tensor, optimizer: torch.optim.Optimizer, weight: float,
                **extras: torch.Tensor | float) -> dict[str, float]:
        """Step ``optimizer`` on ``loss``, the mean over this member's share ``weight`` of a minibatch: the
        gradients of ``weight * loss`` and the weighted metrics are summed over the group first, so every member
        takes the step of the whole minibatch. Returns ``disc_loss`` and ``extras`` of the whole minibatch."""
        optimizer.zero_grad()
        (loss * weight).backward()
        params = [p for group in optimizer.param_groups for p in group["params"]]
        values = [weight * float(torch.as_tensor(v).detach()) for v in (loss, *extras.values())]
        summed = reduce_gradients(params, self.collective, values)
        optimizer.step()
        self.d_steps += 1
        return dict(zip(["disc_loss", *extras], summed))

    def pass_metrics(self, train: dict[str, float], evaluation: dict[str, float]) -> dict[str, float]:
        """Metrics of one pass from its mean step metrics and the evaluation after it."""
        return train | evaluation

    def train_pass(self, policy: Transitions, expert: Transitions) -> list[dict[str, float]]:
        """One pass of minibatch steps over the policy batch, expert minibatches of equal size (in a group, each
        member's share of both); the metrics of each step."""
        steps = []
        for pi, ei in minibatches(len(policy), len(expert), self.minibatch_size, self.rng):
            share = my_rows(len(pi), self.collective)
            steps.append(self.train_step(policy.take(pi[share]), expert.take(ei[share]),
                                         (share.stop - share.start) / len(pi)))
        return steps

    def expert_batch(self, log_prob: LogProbFn | None) -> Transitions:
        """The expert transitions, with the current policy's log-probabilities when they are needed."""
        if not self.needs_log_probs:
            return self.expert
        if log_prob is None:
            raise ValueError(f"{type(self).__name__} needs log_prob(obs, actions) for the expert's log_probs")
        return with_log_probs(self.expert, log_prob)

    def update(self, batch: Transitions, log_prob: LogProbFn | None = None) -> dict[str, float]:
        """Train on one policy batch per the schedule (stop rule applied); metrics with ``disc_trained``."""
        if self.needs_log_probs and batch.log_probs is None:
            raise ValueError(f"{type(self).__name__} needs the policy's log-probabilities of the batch "
                             "(field 'log_probs')")
        expert = self.expert_batch(log_prob)
        cfg, thr = self.schedule, self.schedule.stop_accuracy
        train = self.active and cfg.disc_updates > 0
        before = None
        if train and thr > 0 and not cfg.stop_permanent:
            before = self.evaluate(batch, expert)
            train = not discriminator_wins(before, thr)
        if train:               # the metrics are those of the last pass: only it is evaluated
            for _ in range(cfg.disc_updates):
                steps = self.train_pass(batch, expert)
            out = self.pass_metrics(mean_metrics(steps), self.evaluate(batch, expert))
        else:
            out = before if before is not None else self.evaluate(batch, expert)
        if train and thr > 0 and cfg.stop_permanent and discriminator_wins(out, thr):
            self.active = False
        out["disc_trained"] = float(train)
        return out

    def scale_reward(self, r: np.ndarray) -> np.ndarray:
        """Raw rewards divided by the running standard deviation, folding them into it first (``normalize_reward``),
        or as given; (B,) float32."""
        r = np.asarray(r, np.float32)
        if self.normalize_reward:
            self.reward_scale.update(r)
            r = (r / (self.reward_scale.std() + 1e-8)).astype(np.float32)
        return r

    @torch.no_grad()
    def reward(self, obs: np.ndarray, act: np.ndarray, next_obs: np.ndarray, done: np.ndarray) -> np.ndarray:
        """Relabelled reward of each transition, (B,) float32; ``done`` is ``terminated``."""
        return self.scale_reward(self.raw_reward(obs, act, next_obs, done))

    def over_rows(self, fn: Callable[[Transitions], torch.Tensor], t: Transitions) -> torch.Tensor:
        """``fn`` on all rows of ``t`` (a whole-batch evaluation), each member of a learner group computing its share
        of the rows (:func:`~distirl.nets.collective.gather_rows`); a float32 CPU tensor."""
        return torch.from_numpy(gather_rows(lambda r: to_numpy(fn(t.take(r))), len(t), self.collective))

    def expert_rows(self, fn: Callable[[Transitions], torch.Tensor], expert: Transitions) -> torch.Tensor:
        """:meth:`over_rows` of ``fn`` on the ``expert`` transitions, remembered until the discriminator takes a step
        (an accuracy evaluation's expert half is the same at the next update's stop-rule check while D rests).
        ``fn`` must be the subclass's one evaluation function."""
        memo = self._expert_memo
        if memo is not None and memo[0] is expert and memo[1] == self.d_steps:
            return memo[2]
        out = self.over_rows(fn, expert)
        self._expert_memo = (expert, self.d_steps, out)
        return out

    def state(self) -> dict[str, Any]:
        """Checkpointable state: networks, reward scale, whether the stop rule has fired, the minibatch RNG."""
        return self.network_state() | {"reward_scale": vars(self.reward_scale).copy(), "active": self.active,
                                       "rng": self.rng.bit_generator.state}

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state`."""
        self.load_network_state(state)
        self._expert_memo = None
        vars(self.reward_scale).update(state["reward_scale"])
        self.active = bool(state.get("active", True))
        if "rng" in state:                  # the minibatch order (older checkpoints lack it)
            self.rng.bit_generator.state = state["rng"]
