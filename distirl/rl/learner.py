"""The learner's logic as a plain object: admit fragments, assemble batches, update, evaluate.

The Ray ``LearnerWorker`` and the serial runner both drive this same object.
"""
from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np
import torch

from distirl.data.demos import Transitions
from distirl.envs.make import EnvConfig, spaces_of
from distirl.hardware import keep_heap
from distirl.nets.checkpoint import (
    CheckpointError,
    check_keys,
    check_reward_learner_state,
    checkpoint_bytes,
    load_checkpoint,
    restore_section,
)
from distirl.nets.collective import Collective, Solo, gather_rows
from distirl.nets.device import check_device_name, resolve_device, to_numpy
from distirl.nets.policy import ActorCritic, PolicyConfig
from distirl.rl.batch import fragments_to_batch, reward_transitions
from distirl.rl.behaviour import BehaviourAudit
from distirl.rl.evaluation import EvalConfig, evaluate_policy
from distirl.rl.ppo import PPO, PPOConfig
from distirl.rl.reinforce import REINFORCE, ReinforceConfig
from distirl.rl.rollback import StatePart, UpdateGuard
from distirl.rl.trpo import TRPO, TRPOConfig
from distirl.types import Fragment

LogProbFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


class RewardLearner(Protocol):
    """A learned reward (GAIL, VAIL, AIRL in :mod:`distirl.irl`): trained on each policy batch, then
    asked for the rewards that replace the environment's.

    ``done`` in both calls is ``terminated`` (see :func:`~distirl.rl.batch.reward_transitions`).
    """

    needs_log_probs: bool
    """True: ``update`` needs ``batch.log_probs``, log pi(a|s) of the current policy."""

    def update(self, batch: Transitions, log_prob: LogProbFn) -> dict[str, float]:
        """Learn from one policy batch; ``log_prob(obs, actions)`` is the current policy's (for other data)."""
        ...

    def reward(self, obs: np.ndarray, act: np.ndarray, next_obs: np.ndarray, done: np.ndarray) -> np.ndarray:
        """(B,) rewards of flat transitions: ``scale_reward(raw_reward(...))``."""
        ...

    def raw_reward(self, obs: np.ndarray, act: np.ndarray, next_obs: np.ndarray, done: np.ndarray) -> np.ndarray:
        """(B,) rewards before any running scale (a pure function of the current networks)."""
        ...

    def scale_reward(self, r: np.ndarray) -> np.ndarray:
        """Raw rewards as the policy gets them (divided by a running scale, which this call updates, or as given)."""
        ...

    def state(self) -> dict[str, Any]: ...
    def load_state(self, state: dict[str, Any]) -> None: ...

    def to(self, device: torch.device) -> None:
        """Move its networks (and any tensors it keeps) to ``device``."""
        ...


@dataclass(frozen=True)
class LearnerConfig:
    """Batching and staleness rules of the learner."""

    algorithm: Literal["ppo", "trpo", "reinforce", "sac", "td3", "pcl"] = "ppo"
    """Policy optimiser: ``ppo``, ``trpo`` or ``reinforce`` (on-policy), ``sac`` or ``td3`` (off-policy, replay
    buffer), ``pcl`` (path consistency learning on new and replayed paths; discrete actions)."""
    train_batch_size: int = 4096
    """Environment steps per update (whole fragments are taken, so a batch may be slightly larger)."""
    max_policy_lag: int = 1
    """Fragments produced more than this many versions ago are dropped and counted. An on-policy learner audits
    fragments up to 32 versions behind (:data:`~distirl.rl.behaviour.MAX_KEPT_VERSIONS`) and rejects older ones."""
    log_prob_tolerance: float = 1e-3
    """On-policy learners admit a fragment only when each step's log-probability is that of its action under the
    policy version it claims, to within ``log_prob_tolerance * (1 + |log pi|)`` (:mod:`distirl.rl.behaviour`);
    honest workers differ by float32 rounding, about 1e-6."""
    num_threads: int = 1
    """torch threads of the learner process."""
    num_learners: int = 1
    """Learner actors in a data-parallel group (Ray only; ``ppo`` and ``trpo``): each takes a share of every
    minibatch and the gradients are all-reduced over gloo; the batch stays ``train_batch_size``."""
    collective_timeout_s: float = 60.0
    """A group collective that waits longer than this for a member fails (the member is taken as lost)."""
    balance_rows: bool = False
    """Members of a learner group split each minibatch in shares that follow their pace, so that all reach each
    all-reduce together (:class:`~distirl.nets.collective.RowShares`; for members on unevenly loaded nodes). The
    shares then move with timing, and with them the rounding of the summed gradients, so a run is no longer
    reproducible bit for bit; False: equal shares."""
    device: str = "cpu"
    """Where the learner's networks train: ``cpu``, ``cuda`` (``cuda:N``) or ``auto`` (a GPU when the learner's
    process has one; with Ray, when the cluster has a GPU for every learner). Rollout workers stay on the CPU."""

    def __post_init__(self) -> None:
        if self.train_batch_size < 1 or self.max_policy_lag < 0 or self.num_threads < 1:
            raise ValueError("learner.train_batch_size >= 1, max_policy_lag >= 0 and num_threads >= 1 are required")
        if not 0 < self.log_prob_tolerance <= 1:
            raise ValueError(f"learner.log_prob_tolerance must be in (0, 1], got {self.log_prob_tolerance}")
        if self.num_learners < 1 or self.collective_timeout_s <= 0:
            raise ValueError("learner.num_learners >= 1 and learner.collective_timeout_s > 0 are required")
        if self.num_learners > 1 and self.algorithm not in ("ppo", "trpo"):
            raise ValueError(f"learner.num_learners: {self.num_learners} needs learner.algorithm ppo or trpo, "
                             f"not {self.algorithm}")
        check_device_name(self.device)


class Learner:
    """Holds the policy and its optimiser; turns admitted fragments into policy versions.

    With a reward learner (``reward_learner``, a zero-argument factory so that it can travel to a Ray
    actor), each update first trains it on the policy batch, then relabels the batch with its rewards,
    then takes the policy step (GAIL's order).
    ``policy_init(policy) -> metrics`` runs once on the fresh policy (a behavioural-cloning warm start).
    """

    def __init__(self, *, env: EnvConfig, policy: PolicyConfig, ppo: PPOConfig, learner: LearnerConfig,
                 evaluation: EvalConfig = EvalConfig(), seed: int = 0, trpo: TRPOConfig = TRPOConfig(),
                 reinforce: ReinforceConfig = ReinforceConfig(),
                 reward_learner: Callable[[], RewardLearner] | None = None,
                 policy_init: Callable[[ActorCritic], dict[str, float]] | None = None) -> None:
        torch.set_num_threads(learner.num_threads)
        keep_heap()
        torch.manual_seed(seed)
        self.env_config, self.config, self.eval_config, self.seed = env, learner, evaluation, seed
        obs_space, act_space = spaces_of(env)
        self.policy = ActorCritic(obs_space, act_space, policy)
        if learner.algorithm == "trpo":
            self.algorithm: PPO | TRPO | REINFORCE = TRPO(self.policy, trpo, seed=seed)
            self.gamma, self.lam = trpo.gamma, trpo.lam
        elif learner.algorithm == "reinforce":    # lambda = 1: advantages G_t - V(s_t), returns G_t
            self.algorithm = REINFORCE(self.policy, reinforce)
            self.gamma, self.lam = reinforce.gamma, 1.0
        else:
            self.algorithm = PPO(self.policy, ppo, seed=seed)
            self.gamma, self.lam = ppo.gamma, ppo.lam
        self.init_metrics = policy_init(self.policy) if policy_init is not None else {}
        self._act_bounds = None if self.policy.discrete else (act_space.low, act_space.high)
        self.reward_learner = reward_learner() if reward_learner is not None else None
        self.device = resolve_device(learner.device)
        self.policy.to(self.device)
        if self.reward_learner is not None:
            self.reward_learner.to(self.device)
        self.version = 0
        self.behaviour = BehaviourAudit(self.policy, self.version, max_lag=learner.max_policy_lag,
                                        tolerance=learner.log_prob_tolerance)
        self.env_steps = 0          # steps received (admitted or dropped)
        self.trained_steps = 0
        self.dropped_stale = 0      # fragments dropped for policy lag
        self.pending: list[Fragment] = []
        self.pending_steps = 0
        self.episode_returns: deque[float] = deque(maxlen=100)
        self.episodes = 0
        self.collective: Collective = Solo()
        parts: dict[str, StatePart] = {
            "policy": (self.policy.get_weights, self.policy.set_weights),     # networks and obs statistics
            "optimizer": (self.algorithm.optimizer.state_dict, self.algorithm.optimizer.load_state_dict)}
        if self.reward_learner is not None:
            parts["reward_learner"] = (self.reward_learner.state, self.reward_learner.load_state)
        if isinstance(self.algorithm, PPO):                 # the KL coefficient of ppo.objective kl_penalty
            parts["ppo"] = (self.algorithm.state, self.algorithm.load_state)
        self.guard = UpdateGuard(parts, checked=("policy",))

    def check_behaviour(self, fragment: Fragment) -> None:
        """The admission gate's check: a :class:`~distirl.rl.admission.RejectedFragment` unless the fragment's
        log-probabilities are those of its policy version (:class:`~distirl.rl.behaviour.BehaviourAudit`)."""
        self.behaviour.check(fragment)

    def add(self, fragment: Fragment) -> bool:
        """Admit a fragment unless it is older than ``max_policy_lag`` versions; True when admitted."""
        self.env_steps += fragment.num_steps
        self.episode_returns.extend(fragment.episode_returns.tolist())
        self.episodes += len(fragment.episode_returns)
        if self.version - fragment.policy_version > self.config.max_policy_lag:
            self.dropped_stale += 1
            return False
        self.pending.append(fragment)
        self.pending_steps += fragment.num_steps
        return True

    def join(self, collective: Collective) -> None:
        """Update data-parallel in ``collective`` (a learner group whose members all hold this state and are given
        the same fragments in the same order): each computes its share of every minibatch. ``learner.num_learners``
        allows PPO and TRPO only (:class:`LearnerConfig`); a reward learner must be able to join too."""
        join_reward = getattr(self.reward_learner, "join", None)
        if collective.world_size > 1 and self.reward_learner is not None and join_reward is None:
            raise ValueError(f"{type(self.reward_learner).__name__} cannot train in a learner group")
        self.collective = self.algorithm.collective = collective
        if join_reward is not None:
            join_reward(collective)

    def discard_pending(self) -> None:
        """Drop the admitted fragments not yet trained on (a learner group's failed step)."""
        self.pending, self.pending_steps = [], 0

    def ready(self) -> bool:
        """Enough admitted steps for one update."""
        return self.pending_steps >= self.config.train_batch_size

    def update(self) -> dict[str, float]:
        """One policy update on the pending fragments; bumps the policy version. An update whose losses or
        resulting weights are not finite is rolled back (:class:`~distirl.rl.rollback.UpdateGuard`: policy, critic,
        optimiser, observation statistics and reward learner as before it) and counted in ``nonfinite_updates``;
        its fragments are dropped and the version still moves on (to the same weights), so the drivers' credit and
        broadcast rules go on as after any update."""
        fragments, self.pending, self.pending_steps = self.pending, [], 0
        losses: dict[str, float] = {}
        extra: dict[str, float] = {}            # stay empty when the update raised and was rolled back
        with self.guard.update("policy update") as step:
            losses, extra = self._update_on(fragments)
            step.losses = losses
        metrics = losses | extra
        if not step.rolled_back:
            self.trained_steps += sum(f.num_steps for f in fragments)
        self.version += 1
        self.behaviour.record(self.version)
        lags = [self.version - 1 - f.policy_version for f in fragments]
        metrics.update(policy_version=self.version, batch_steps=sum(f.num_steps for f in fragments),
                       mean_policy_lag=float(np.mean(lags)), env_steps=self.env_steps,
                       dropped_stale=self.dropped_stale, episodes=self.episodes, nonfinite_updates=self.guard.count)
        if self.episode_returns:
            metrics["train_return"] = float(np.mean(self.episode_returns))
        return metrics

    def _update_on(self, fragments: list[Fragment]) -> tuple[dict[str, float], dict[str, float]]:
        """Reward learner step, observation statistics and the policy step on ``fragments``: the algorithm's metrics
        (its losses, which must be finite) and the reward learner's."""
        flat, sampled = self._policy_transitions(fragments) if self.reward_learner is not None else (None, None)
        reward_metrics = self.train_reward_learner(flat, sampled) if flat is not None else {}
        for f in fragments:
            self.policy.obs_rms.update(f.obs.reshape(-1, f.obs.shape[-1]))
        terminal_value = None
        if self.reward_learner is not None and hasattr(self.reward_learner, "terminal_value"):
            terminal_value = float(self.reward_learner.terminal_value(self.gamma))
            reward_metrics["absorbing_value"] = terminal_value
        rewards = self.relabel(fragments, flat) if flat is not None else None
        if rewards is not None:
            reward_metrics["irl_reward_mean"] = float(np.mean(np.concatenate([r.reshape(-1) for r in rewards])))
        # GAE runs in float64 and is cast to float32: |A_t| <= T * (max |r| + 2 max |V|) over a fragment of T
        # steps, which admission keeps far below float32's 3.4e38 (FragmentSpec.max_abs)
        batch = fragments_to_batch(fragments, self.policy, self.gamma, self.lam, rewards, terminal_value,
                                   self.collective)
        return self.algorithm.update(batch), reward_metrics

    def _clip(self, actions: np.ndarray) -> np.ndarray:
        """Actions as the env received them (clipped to the Box bounds), the form demonstrations store."""
        if self._act_bounds is None:
            return actions
        return np.clip(actions, *self._act_bounds).astype(np.float32)

    def relabel(self, fragments: list[Fragment], t: Transitions) -> list[np.ndarray]:
        """Each fragment's (T, M) rewards from the reward learner (actions clipped as the env saw them): the raw
        rewards of the whole batch, split over a learner group, then scaled fragment by fragment in order, so the
        running reward scale sees the same sequence whatever the group size; ``t`` is their flat transitions
        (:meth:`_policy_transitions`)."""
        raw = gather_rows(lambda r: np.asarray(self.reward_learner.raw_reward(
            t.obs[r], t.actions[r], t.next_obs[r], t.done[r]), np.float32), len(t), self.collective)
        out, offset = [], 0
        for f in fragments:
            scaled = self.reward_learner.scale_reward(raw[offset:offset + f.num_steps])
            out.append(np.asarray(scaled, np.float32).reshape(f.rewards.shape))
            offset += f.num_steps
        return out

    def log_prob(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """log pi(a|s) of the current policy, (B,) float32 (for reward learners that need it)."""
        with torch.no_grad():
            dist = self.policy.distribution(self.policy.normalize(obs))
            lp = self.policy.log_prob(dist, torch.as_tensor(actions, device=self.device))
            return to_numpy(lp).astype(np.float32)

    def group_log_prob(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """:meth:`log_prob` of a whole batch, each member of a learner group computing its share of the rows."""
        return gather_rows(lambda r: self.log_prob(obs[r], actions[r]), len(obs), self.collective)

    def _policy_transitions(self, fragments: list[Fragment]) -> tuple[Transitions, np.ndarray]:
        """The fragments' transitions, flat, actions clipped as the env saw them (``log_probs`` unset), and the
        actions as sampled."""
        parts = [reward_transitions(f) for f in fragments]
        sampled = np.concatenate([t.actions for t in parts])
        return Transitions(obs=np.concatenate([t.obs for t in parts]), actions=self._clip(sampled),
                           next_obs=np.concatenate([t.next_obs for t in parts]),
                           done=np.concatenate([t.done for t in parts])), sampled

    def train_reward_learner(self, batch: Transitions, sampled: np.ndarray) -> dict[str, float]:
        """Train the reward learner on the update's flat transitions (actions clipped as the env saw them; the
        policy's log-probabilities, when it needs them, of the ``sampled`` actions)."""
        if self.reward_learner.needs_log_probs:
            batch = dataclasses.replace(batch, log_probs=self.group_log_prob(batch.obs, sampled))
        return self.reward_learner.update(batch, self.group_log_prob)

    def weights(self) -> dict[str, np.ndarray]:
        """Current policy weights and normaliser statistics."""
        return self.policy.get_weights()

    def evaluate(self, episodes: int | None = None) -> float:
        """Mean true return of the deterministic policy over fresh evaluation episodes."""
        return evaluate_policy(self.policy, self.env_config, episodes=episodes or self.eval_config.episodes,
                               first_seed=self.seed + self.eval_config.seed_offset)

    def state_tree(self) -> dict[str, Any]:
        """The checkpoint as plain data: weights, optimiser, counters and the update's minibatch RNG (PPO, TRPO)."""
        ckpt = {"weights": self.weights(), "optimizer": self.algorithm.optimizer.state_dict(),
                "version": self.version, "env_steps": self.env_steps, "trained_steps": self.trained_steps,
                "episodes": self.episodes, "dropped_stale": self.dropped_stale,
                "nonfinite_updates": self.guard.count,
                "architecture": {k: tuple(v.shape) for k, v in self.policy.state_dict().items()}}
        rng = getattr(self.algorithm, "rng", None)
        if rng is not None:
            ckpt["algorithm_rng"] = rng.bit_generator.state
        if self.reward_learner is not None:
            ckpt["reward_learner"] = self.reward_learner.state()
        if isinstance(self.algorithm, PPO):
            ckpt["ppo"] = self.algorithm.state()
        return ckpt

    def state(self) -> bytes:
        """Checkpoint bytes of :meth:`state_tree`."""
        return checkpoint_bytes(self.state_tree())

    def load_state(self, data: bytes, source: str = "checkpoint") -> None:
        """Restore :meth:`state` (no code runs while loading); a corrupt checkpoint or one of another architecture
        is a ValueError naming ``source`` or the parameter."""
        self.load_state_tree(load_checkpoint(data, source), source)

    @staticmethod
    def check_state_tree(ckpt: Any, source: str = "checkpoint", *, reward_learner: bool | None = None) -> None:
        """A :class:`~distirl.nets.checkpoint.CheckpointError` (a ValueError) naming ``source`` and the key unless
        ``ckpt`` has the sections and counters of :meth:`state_tree` with their types, is an on-policy learner's (no
        SAC or TD3 section) and, where ``reward_learner`` says whether this learner has one, holds a reward learner's
        state exactly when it does."""
        check_keys(ckpt, {"weights": dict, "optimizer": dict, "version": int, "env_steps": int, "trained_steps": int,
                          "episodes": int, "dropped_stale": int}, source,
                   optional={"nonfinite_updates": int, "algorithm_rng": dict, "architecture": dict,
                             "reward_learner": dict, "ppo": dict})
        off_policy = [k for k in ("sac", "td3") if k in ckpt]
        if off_policy:
            raise CheckpointError(f"{source}: a checkpoint of an off-policy ({off_policy[0]}) learner (key "
                                  f"'{off_policy[0]}'), not of an on-policy one")
        check_reward_learner_state(ckpt, source, reward_learner)
        beta = ckpt.get("ppo", {}).get("kl_beta", 1.0)
        if not (isinstance(beta, float) and 0 < beta < float("inf")):
            raise CheckpointError(f"{source}: key 'ppo.kl_beta' must be a float > 0, got {beta!r}")

    def load_state_tree(self, ckpt: dict[str, Any], source: str = "checkpoint") -> None:
        """Restore a checkpoint tree that :func:`~distirl.nets.checkpoint.load_checkpoint` read; a
        :class:`~distirl.nets.checkpoint.CheckpointError` naming ``source`` and the key when it is not one of this
        learner's (:meth:`check_state_tree`, the policy's architecture)."""
        self.check_state_tree(ckpt, source, reward_learner=self.reward_learner is not None)
        restore_section(source, "weights", self.policy.set_weights, ckpt)
        restore_section(source, "optimizer", self.algorithm.optimizer.load_state_dict, ckpt)
        for key in ("version", "env_steps", "trained_steps", "episodes", "dropped_stale"):
            setattr(self, key, int(ckpt[key]))
        self.guard.count = int(ckpt.get("nonfinite_updates", 0))       # older checkpoints lack it
        if "algorithm_rng" in ckpt and getattr(self.algorithm, "rng", None) is not None:
            self.algorithm.rng.bit_generator.state = ckpt["algorithm_rng"]
        if self.reward_learner is not None:
            restore_section(source, "reward_learner", self.reward_learner.load_state, ckpt)
        if "ppo" in ckpt and isinstance(self.algorithm, PPO):     # older checkpoints lack it: beta as configured
            self.algorithm.load_state(ckpt["ppo"])
        self.behaviour.reset(self.version)
