"""The off-policy learner: admitted fragments go into a replay buffer and each received environment step pays for
``updates_per_step`` gradient steps (SAC or TD3) on uniform minibatches (the replay-ratio rule)."""
from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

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
from distirl.nets.device import resolve_device
from distirl.nets.policy import PolicyConfig
from distirl.nets.squashed import DeterministicActor, PolicyKind, SquashedGaussianActor
from distirl.rl.batch import reward_transitions
from distirl.rl.evaluation import EvalConfig, evaluate_policy
from distirl.rl.learner import Learner, LearnerConfig, RewardLearner
from distirl.rl.offpolicy_config import OffPolicyConfig, halved_lr
from distirl.rl.pcl_learner import PCLLearner
from distirl.rl.replay import FIELDS, ReplayBuffer
from distirl.rl.rollback import StatePart, UpdateGuard, tree_finite
from distirl.rl.sac import SAC, SACConfig
from distirl.rl.td3 import TD3, TD3Config
from distirl.types import Fragment

OFF_POLICY = ("sac", "td3")
"""``learner.algorithm`` values served by :class:`OffPolicyLearner` (each has a config section of its name)."""


def policy_kind(algorithm: str) -> PolicyKind:
    """The actor the samplers of ``learner.algorithm`` run."""
    return {"sac": "squashed", "td3": "deterministic"}.get(algorithm, "gaussian")  # type: ignore[return-value]


def gradient_steps_owed(added_before: int, added_after: int, learning_starts: int, ratio: float) -> float:
    """Gradient steps earned by the steps numbered ``added_before .. added_after`` (counted from the run's start):
    ``ratio`` per step beyond the first ``learning_starts``."""
    return ratio * max(0, added_after - max(learning_starts, added_before))


class OffPolicyLearner:
    """Holds the actor, the SAC or TD3 update and the replay buffer; the same interface as
    :class:`~distirl.rl.learner.Learner`, so both backends drive it unchanged.

    A policy version is ``learner.train_batch_size`` received steps: the learner then takes the gradient steps
    they paid for and the driver broadcasts the new weights. Nothing is dropped for policy lag (off-policy data
    stays useful); workers are still throttled by the credit rule, so they cannot run far ahead of the updates."""

    def __init__(self, *, env: EnvConfig, policy: PolicyConfig, learner: LearnerConfig, sac: SACConfig = SACConfig(),
                 td3: TD3Config = TD3Config(), evaluation: EvalConfig = EvalConfig(), seed: int = 0,
                 reward_learner: Callable[[], RewardLearner] | None = None) -> None:
        torch.set_num_threads(learner.num_threads)
        keep_heap()
        torch.manual_seed(seed)
        self.env_config, self.config, self.eval_config, self.seed = env, learner, evaluation, seed
        is_td3 = learner.algorithm == "td3"
        self.offpolicy: OffPolicyConfig = td3 if is_td3 else sac
        obs_space, act_space = spaces_of(env)
        self.device = resolve_device(learner.device)
        self.policy: SquashedGaussianActor | DeterministicActor = (
            DeterministicActor(obs_space, act_space, policy, td3.exploration_noise) if is_td3
            else SquashedGaussianActor(obs_space, act_space, policy)).to(self.device)
        self.reward_learner = reward_learner() if reward_learner is not None else None
        if self.reward_learner is not None:
            self.reward_learner.to(self.device)
        # a reward learner with absorbing states keeps indicator-augmented rows (and their self-loops) in the buffer
        self.augment = getattr(self.reward_learner, "augment", None)
        absorbing = self.augment is not None
        self.algorithm = (TD3 if is_td3 else SAC)(self.policy, self.offpolicy, policy, seed=seed, absorbing=absorbing)
        self.buffer = ReplayBuffer(self.offpolicy.buffer_size, self.policy.obs_dim + int(absorbing),
                                   self.policy.act_dim)
        self.rng = np.random.default_rng(seed)
        self.version = 0
        self.env_steps = 0
        self.trained_steps = 0
        self.gradient_steps = 0
        self.dropped_stale = 0          # always 0: kept for the shared metrics
        self.pending_steps = 0          # received since the last version
        self._owed = 0.0
        self._lags: list[int] = []
        self.episode_returns: deque[float] = deque(maxlen=100)
        self.episodes = 0
        parts: dict[str, StatePart] = {
            "actor": (self.policy.get_weights, self.policy.set_weights),
            # critics, targets, optimisers, temperature, noise generator: the algorithm's checkpoint section
            "algorithm": (self.algorithm.state, self.algorithm.load_state)}
        if self.reward_learner is not None:
            parts["reward_learner"] = (self.reward_learner.state, self.reward_learner.load_state)
        self.guard = UpdateGuard(parts, checked=("actor", "algorithm"))

    def check_behaviour(self, fragment: Fragment) -> None:
        """The admission gate's check: none, since an off-policy update never reads a fragment's log-probabilities
        (it keeps actions and rewards, and draws its own actions from the current policy)."""

    def add(self, fragment: Fragment) -> bool:
        """Store every transition of ``fragment`` in the replay buffer; always True."""
        tr = reward_transitions(fragment)
        rewards = fragment.rewards.reshape(-1)
        if self.reward_learner is not None:     # relabelled at sampling time; the env's reward is never used
            tr = tr if self.augment is None else self.augment(tr)
            rewards = np.zeros(len(tr), np.float32)
        before = self.env_steps
        self.buffer.add(tr.obs, tr.actions, rewards, tr.next_obs, tr.done.astype(np.float32))
        self.env_steps += fragment.num_steps
        self.pending_steps += fragment.num_steps
        self._owed += gradient_steps_owed(before, self.env_steps, self.offpolicy.learning_starts,
                                          self.offpolicy.updates_per_step)
        self._lags.append(self.version - fragment.policy_version)
        self.episode_returns.extend(fragment.episode_returns.tolist())
        self.episodes += len(fragment.episode_returns)
        return True

    def ready(self) -> bool:
        """A version's worth of new steps has arrived."""
        return self.pending_steps >= self.config.train_batch_size

    def minibatch(self) -> dict[str, torch.Tensor]:
        """A uniform minibatch from the replay buffer, as tensors; rewards from the reward learner when there is
        one (relabelled now, with its current parameters)."""
        b = self.buffer.sample(self.offpolicy.batch_size, self.rng)
        if self.reward_learner is not None:
            b["rewards"] = self.reward_learner.reward(b["obs"], b["actions"], b["next_obs"], b["terminated"] > 0.5) \
                if self.augment is None else self.reward_learner.reward_augmented(b["obs"], b["actions"], b["next_obs"])
            b["rewards"] = np.asarray(b["rewards"], np.float32)
        return {f: torch.from_numpy(b[f]).to(self.device) for f in FIELDS}

    def train_reward_learner(self) -> dict[str, float]:
        """One schedule of the reward learner on a uniform replay sample of ``reward_rows`` rows (0:
        ``learner.train_batch_size``; from the newest ``reward_window`` when set) against the expert data (DAC's
        discriminator step)."""
        c = self.offpolicy
        b = self.buffer.sample(c.reward_rows or self.config.train_batch_size, self.rng, newest=c.reward_window)
        batch = Transitions(obs=b["obs"], actions=b["actions"], next_obs=b["next_obs"], done=b["terminated"] > 0.5)
        if self.augment is None:
            return self.reward_learner.update(batch, None)
        return self.reward_learner.update_augmented(batch)

    def update(self) -> dict[str, float]:
        """The gradient steps the new steps paid for; bumps the policy version. The state is snapshot once per call
        (:class:`~distirl.rl.rollback.UpdateGuard`); the gradient steps stop at the first with a non-finite loss, and
        then, or when the resulting state is not finite, the whole call is rolled back (actor, critics, targets,
        optimisers, temperature, reward learner) and counted in ``nonfinite_updates``; its gradient steps are lost."""
        n = int(self._owed)
        self._owed -= n
        sums: dict[str, float] = {}
        counts: dict[str, int] = {}
        reward_metrics: dict[str, float] = {}
        c = self.offpolicy
        with self.guard.update(f"{self.config.algorithm} update") as step:
            reward_metrics = self.train_reward_learner() if self.reward_learner is not None else {}
            for i in range(n):
                for group in self.algorithm.actor_opt.param_groups:
                    group["lr"] = halved_lr(c.lr, self.gradient_steps + i, c.actor_lr_halving)
                losses = self.algorithm.update(self.minibatch())
                for k, v in losses.items():
                    sums[k], counts[k] = sums.get(k, 0.0) + v, counts.get(k, 0) + 1
                if not tree_finite(losses):     # a float per loss: checking each step costs nothing
                    step.losses = losses
                    break
        metrics = {k: v / counts[k] for k, v in sums.items()} | reward_metrics  # TD3's actor reports every d steps
        if not step.rolled_back:
            self.gradient_steps += n
            self.trained_steps += self.pending_steps
        metrics["actor_lr"] = self.algorithm.actor_opt.param_groups[0]["lr"]
        self.version += 1
        learning = max(1, self.env_steps - self.offpolicy.learning_starts)
        metrics.update(policy_version=self.version, batch_steps=self.pending_steps, gradient_steps=self.gradient_steps,
                       updates_per_env_step=self.gradient_steps / learning if self.gradient_steps else 0.0,
                       replay_size=len(self.buffer), mean_policy_lag=float(np.mean(self._lags)) if self._lags else 0.0,
                       env_steps=self.env_steps, dropped_stale=0, episodes=self.episodes,
                       nonfinite_updates=self.guard.count)
        if self.episode_returns:
            metrics["train_return"] = float(np.mean(self.episode_returns))
        self.pending_steps, self._lags = 0, []
        return metrics

    def weights(self) -> dict[str, np.ndarray]:
        """The actor's weights (what workers and the evaluator need)."""
        return self.policy.get_weights()

    def evaluate(self, episodes: int | None = None) -> float:
        """Mean true return of the deterministic policy (SAC: tanh of the mean; TD3: mu(s)) over fresh evaluation
        episodes."""
        return evaluate_policy(self.policy, self.env_config, episodes=episodes or self.eval_config.episodes,
                               first_seed=self.seed + self.eval_config.seed_offset)

    def state_tree(self) -> dict[str, Any]:
        """The checkpoint as plain data: actor, the algorithm's state under its name (critics, targets, optimisers,
        SAC's temperature), counters, sampling RNG and (with ``checkpoint_buffer``) the replay buffer."""
        ckpt: dict[str, Any] = {
            "weights": self.weights(), self.config.algorithm: self.algorithm.state(), "version": self.version,
            "env_steps": self.env_steps, "trained_steps": self.trained_steps, "episodes": self.episodes,
            "gradient_steps": self.gradient_steps, "dropped_stale": 0, "owed": self._owed,
            "nonfinite_updates": self.guard.count,
            "rng": self.rng.bit_generator.state,
            "architecture": {k: tuple(v.shape) for k, v in self.policy.state_dict().items()}}
        if self.offpolicy.checkpoint_buffer:
            ckpt["replay"] = self.buffer.state()
        if self.reward_learner is not None:
            ckpt["reward_learner"] = self.reward_learner.state()
        return ckpt

    def state(self) -> bytes:
        """Checkpoint bytes of :meth:`state_tree`."""
        return checkpoint_bytes(self.state_tree())

    def load_state(self, data: bytes, source: str = "checkpoint") -> None:
        """Restore :meth:`state` (no code runs while loading); a corrupt checkpoint or one of another
        architecture is a ValueError naming ``source`` or the parameter."""
        self.load_state_tree(load_checkpoint(data, source), source)

    @staticmethod
    def check_state_tree(ckpt: Any, source: str = "checkpoint", *, algorithm: str,
                         reward_learner: bool | None = None) -> None:
        """A :class:`~distirl.nets.checkpoint.CheckpointError` (a ValueError) naming ``source`` and the key unless
        ``ckpt`` has the sections and counters of :meth:`state_tree` with their types, is a checkpoint of the
        off-policy ``algorithm`` (sac, td3) and, where ``reward_learner`` says whether this learner has one, holds a
        reward learner's state exactly when it does."""
        if not isinstance(ckpt, dict) or algorithm not in ckpt:
            held = ""
            if isinstance(ckpt, dict):
                other = [k for k in OFF_POLICY if k in ckpt]
                if other:
                    held = f": it holds a {other[0]} learner's state (key '{other[0]}')"
                elif "optimizer" in ckpt:
                    held = ": it is an on-policy learner's (key 'optimizer')"
            raise CheckpointError(f"{source}: not a checkpoint of an off-policy ({algorithm}) learner{held}")
        check_keys(ckpt, {"weights": dict, algorithm: dict, "version": int, "env_steps": int, "trained_steps": int,
                          "episodes": int, "gradient_steps": int, "owed": float, "rng": dict}, source,
                   optional={"nonfinite_updates": int, "replay": dict, "architecture": dict, "reward_learner": dict})
        check_reward_learner_state(ckpt, source, reward_learner)

    def load_state_tree(self, ckpt: dict[str, Any], source: str = "checkpoint") -> None:
        """Restore a checkpoint tree that :func:`~distirl.nets.checkpoint.load_checkpoint` read; a
        :class:`~distirl.nets.checkpoint.CheckpointError` naming ``source`` and the key when it is not one of this
        learner's (:meth:`check_state_tree`, the actor's architecture)."""
        algorithm = self.config.algorithm
        self.check_state_tree(ckpt, source, algorithm=algorithm, reward_learner=self.reward_learner is not None)
        restore_section(source, "weights", self.policy.set_weights, ckpt)
        restore_section(source, algorithm, self.algorithm.load_state, ckpt)
        for key in ("version", "env_steps", "trained_steps", "episodes", "gradient_steps"):
            setattr(self, key, int(ckpt[key]))
        self._owed = float(ckpt["owed"])
        self.guard.count = int(ckpt.get("nonfinite_updates", 0))       # older checkpoints lack it
        restore_section(source, "rng", lambda state: setattr(self.rng.bit_generator, "state", state), ckpt)
        if "replay" in ckpt:
            restore_section(source, "replay", self.buffer.load_state, ckpt)
        if self.reward_learner is not None:
            restore_section(source, "reward_learner", self.reward_learner.load_state, ckpt)


def make_learner(**kwargs: Any) -> Learner | OffPolicyLearner | PCLLearner:
    """The learner ``learner.algorithm`` names: :class:`OffPolicyLearner` for ``sac`` and ``td3``,
    :class:`~distirl.rl.pcl_learner.PCLLearner` for ``pcl``, else the on-policy one."""
    if kwargs["learner"].algorithm in OFF_POLICY:
        return OffPolicyLearner(**kwargs)
    if kwargs["learner"].algorithm == "pcl":
        return PCLLearner(**kwargs)
    return Learner(**kwargs)
