"""Model-based RL data aggregation (Nagabandi et al. 2018, Algorithm 1; the seed's Algorithm 1):
random-action rollouts D_RAND, then repeatedly train f_theta on D_RAND + D_RL and add the MPC
controller's own rollouts to D_RL.

Episodes come from a :class:`Collector`: :class:`LocalCollector` runs them in this process; the Ray
collector (``distirl.actors.mbrl_collector``) runs them on rollout workers that ship them over the ZeroMQ
queue. Each episode's randomness (reset, random actions, the planner's draws) comes from its own seed, so both
collectors give the same episodes from the same model.

A decision step holds one action for ``action_repeat`` environment steps; the model learns those
coarse transitions (the control-rate reduction keeps horizons in seconds affordable at 250-500 Hz).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal, Protocol

import gymnasium as gym
import numpy as np

from distirl.planning.dynamics import stack_history


@dataclass(frozen=True)
class Episode:
    """One episode at the decision rate."""

    obs: np.ndarray
    """(T + 1, D) float32: observations at each decision (and the last one)."""
    actions: np.ndarray
    """(T, A) float32: the actions held over each decision step."""
    ret: float
    """Undiscounted return over all environment steps."""
    env_steps: int
    """Environment steps taken."""
    terminated: bool
    """Ended by the environment's termination (not the time limit)."""
    seed: int = -1
    """The episode's seed (reset, random actions, planner draws)."""
    plan_ms: float = 0.0
    """Wall milliseconds spent planning in this episode (0 for random actions)."""
    plans: int = 0
    """Plans made in this episode."""
    evaluations: int = 0
    """Candidate sequences scored in this episode."""

    def __post_init__(self) -> None:
        if self.obs.ndim != 2 or self.actions.ndim != 2 or self.obs.shape[0] != self.actions.shape[0] + 1:
            raise ValueError(f"episode: obs {self.obs.shape} must have one row more than actions {self.actions.shape}")
        if self.plan_ms < 0 or self.plans < 0 or self.evaluations < 0 or self.env_steps < self.actions.shape[0]:
            raise ValueError(f"episode: negative counters or env_steps {self.env_steps} < decisions "
                             f"{self.actions.shape[0]}")


ActFn = Callable[[np.ndarray], np.ndarray]


def run_episode(env: gym.Env, act: ActFn, *, seed: int, action_repeat: int = 1) -> Episode:
    """Run one episode; each decision's action is held ``action_repeat`` env steps. A decision step cut short
    by the episode's end is not recorded as a transition (its return still counts)."""
    obs, _ = env.reset(seed=seed)
    obs_list, act_list = [np.asarray(obs, np.float32)], []
    ret, steps, terminated, done = 0.0, 0, False, False
    while not done:
        a = np.asarray(act(obs_list[-1]), np.float32)
        for i in range(action_repeat):  # noqa: B007  (i is read after the loop)
            obs, r, te, tr, _ = env.step(a)
            ret += float(r)
            steps += 1
            done = bool(te or tr)
            terminated = bool(te)
            if done:
                break
        if i == action_repeat - 1 or terminated:
            obs_list.append(np.asarray(obs, np.float32))
            act_list.append(a)
    acts = np.stack(act_list) if act_list else np.zeros((0, env.action_space.shape[0]), np.float32)
    return Episode(obs=np.stack(obs_list), actions=acts, ret=ret, env_steps=steps, terminated=terminated, seed=seed)


def uniform_policy(low: np.ndarray, high: np.ndarray, rng: np.random.Generator) -> ActFn:
    """Actions drawn uniformly in ``[low, high]`` (D_RAND)."""
    return lambda obs: rng.uniform(low, high).astype(np.float32)


Policy = Literal["random", "mpc"]


class Collector(Protocol):
    """Runs episodes of the uniform-random policy or of the MPC controller on the current model."""

    def set_model(self, model) -> None:
        """Adopt the trained model (its weights and version) for the next ``mpc`` episodes."""

    def collect(self, policy: Policy, seeds: list[int]) -> list[Episode]:
        """One episode per seed, returned in the order of ``seeds``."""


class LocalCollector:
    """Episodes in this process, one after another, with the caller's controller (which holds the model).
    Random actions are uniform within the planner's bounds ``lower``, ``upper`` (the controller's own range)."""

    def __init__(self, *, env: gym.Env, controller, action_repeat: int, lower: np.ndarray, upper: np.ndarray) -> None:
        self.env, self.controller, self.action_repeat = env, controller, action_repeat
        self.lower, self.upper = np.asarray(lower, np.float64), np.asarray(upper, np.float64)

    def set_model(self, model) -> None:
        """Nothing to do: the controller's planner scores with the caller's model object."""

    def collect(self, policy: Policy, seeds: list[int]) -> list[Episode]:
        """Run the episodes here; planning counters come from the controller."""
        return [self._one(policy, s) for s in seeds]

    def _one(self, policy: Policy, seed: int) -> Episode:
        if policy == "random":
            act = uniform_policy(self.lower, self.upper, np.random.default_rng([seed, 1]))
            return run_episode(self.env, act, seed=seed, action_repeat=self.action_repeat)
        ctl = self.controller
        ctl.reset(seed=seed)
        plans, evals = len(ctl.plan_ms), ctl.evaluations
        ep = run_episode(self.env, ctl.act, seed=seed, action_repeat=self.action_repeat)
        return replace(ep, plan_ms=float(sum(ctl.plan_ms[plans:])), plans=len(ctl.plan_ms) - plans,
                       evaluations=ctl.evaluations - evals)


class TransitionData:
    """The aggregated dataset ``D_RAND + D_RL`` of decision-step transitions."""

    def __init__(self) -> None:
        self.episodes: list[Episode] = []

    def add(self, episode: Episode) -> None:
        """Append an episode's transitions."""
        self.episodes.append(episode)

    def arrays(self, history: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(z (N, Z), a (N, A), o' (N, D))``: model states (:func:`stack_history`; observations for
        ``history`` 0), actions and next observations."""
        eps = [e for e in self.episodes if e.actions.shape[0]]
        s = np.concatenate([stack_history(e.obs, e.actions, history)[:-1] for e in eps])
        a = np.concatenate([e.actions for e in eps])
        s2 = np.concatenate([e.obs[1:] for e in eps])
        return s, a, s2

    def __len__(self) -> int:
        return int(sum(e.actions.shape[0] for e in self.episodes))


@dataclass(frozen=True)
class MBRLConfig:
    """Algorithm 1's schedule: random data, aggregation iterations, evaluation."""

    random_episodes: int = 5
    """Episodes of uniform random actions in D_RAND."""
    iterations: int = 5
    """Aggregation iterations (train the model, then run the controller)."""
    episodes_per_iter: int = 1
    """Controller episodes added to D_RL per iteration."""
    eval_episodes: int = 10
    """Episodes of the final controller for the reported return (not added to the data)."""
    heldout_episodes: int = 2
    """Random-action episodes kept out of training for the prediction-error report."""
    error_horizon: int = 0
    """H of the H-step prediction error; 0 uses the planning horizon."""

    def __post_init__(self) -> None:
        for name in ("random_episodes", "eval_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"train.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("iterations", "episodes_per_iter", "heldout_episodes", "error_horizon"):
            if getattr(self, name) < 0:
                raise ValueError(f"train.{name} must be >= 0, got {getattr(self, name)}")


def as_pairs(episodes: list[Episode]) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(states, actions)`` pairs for :func:`~distirl.planning.dynamics.prediction_errors`."""
    return [(e.obs, e.actions) for e in episodes if e.actions.shape[0]]


class ModelBasedRL:
    """Algorithm 1 as a plain object: :meth:`collect_random`, then :meth:`iteration` repeatedly, then
    :meth:`evaluate`. The collector runs the episodes; after each fit it gets the model (it refreshes remote
    copies), and ``on_trained`` is called too (planner actors)."""

    def __init__(self, *, collector: Collector, model, config: MBRLConfig, seed: int,
                 on_trained: Callable[[object], None] | None = None) -> None:
        self.collector, self.model, self.config, self.seed = collector, model, config, seed
        self.on_trained = on_trained
        self.data = TransitionData()
        self.heldout: list[Episode] = []
        self.env_steps = 0
        self._episode_seed = seed * 100_003

    def _seeds(self, n: int) -> list[int]:
        first = self._episode_seed + 1
        self._episode_seed += n
        return list(range(first, first + n))

    def collect_random(self) -> dict[str, float]:
        """D_RAND (and the held-out random episodes, which are not trained on)."""
        n = self.config.random_episodes
        eps = self.collector.collect("random", self._seeds(n + self.config.heldout_episodes))
        for ep in eps[:n]:
            self.data.add(ep)
            self.env_steps += ep.env_steps
        self.heldout.extend(eps[n:])
        return {"random_return": float(np.mean([e.ret for e in eps[:n]])), "env_steps": self.env_steps}

    def train_model(self) -> float:
        """Fit the model on D_RAND + D_RL and hand it to the collector; returns the final training loss."""
        loss = self.model.train(*self.data.arrays(self.model.config.history))
        self.collector.set_model(self.model)
        if self.on_trained is not None:
            self.on_trained(self.model)
        return loss

    def iteration(self) -> dict[str, float]:
        """Train, then add ``episodes_per_iter`` controller episodes to D_RL."""
        loss = self.train_model()
        eps = self.collector.collect("mpc", self._seeds(self.config.episodes_per_iter))
        for ep in eps:
            self.data.add(ep)
            self.env_steps += ep.env_steps
        row = {"train_loss": loss, "mpc_return": float(np.mean([e.ret for e in eps])) if eps else float("nan"),
               "env_steps": self.env_steps, "transitions": len(self.data)}
        if eps:
            row["plan_ms"] = sum(e.plan_ms for e in eps) / max(sum(e.plans for e in eps), 1)
        return row

    def evaluate(self, base_seed: int) -> list[Episode]:
        """``eval_episodes`` controller episodes with the current model (seeds ``base_seed + i``)."""
        return self.collector.collect("mpc", [base_seed + i for i in range(self.config.eval_episodes)])
