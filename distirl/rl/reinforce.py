"""REINFORCE, the vanilla policy gradient (Williams 1992, "Simple statistical gradient-following algorithms
for connectionist reinforcement learning"), with reward-to-go and an optional learned baseline.

    grad J(theta) ~= 1/N sum_i sum_t grad log pi_theta(a_it | s_it) (G_it - b(s_it))

with G_t = sum_{t' >= t} gamma^(t' - t) r_t' the reward-to-go (the causality form of the lecture's
``(sum_t grad log pi) (sum_t r)``) and b(s) = V_phi(s) a value baseline fitted to G by regression, or 0.
One gradient step per batch; the discount weight gamma^t of the exact discounted gradient is dropped, as in
every common implementation.

Cut episodes. A fragment holds ``rollout.fragment_length`` steps per env copy, so an episode may run across
fragments or be cut by a time limit. The learner's batches come from :func:`distirl.rl.gae.gae` with
lambda = 1, which telescopes to ``A_t = G_t - V(s_t)`` and ``returns = G_t``, where the sum stops at the
episode's end or at the fragment's last step and, unless the episode terminated there, is completed by
``gamma * V(s')`` (see :func:`reward_to_go`). With the baseline on, a cut therefore bootstraps from the learned
baseline. With the baseline off, V is fixed at 0 (the critic's output layer is zeroed and never trained), so a
cut episode's reward-to-go counts only the rewards inside the fragment; for the unbiased estimator without a
baseline, make ``rollout.fragment_length`` at least the episode length.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from distirl.nets.optim import adam
from distirl.nets.policy import ActorCritic
from distirl.rl.gae import standardize_advantages
from distirl.types import Batch


@dataclass(frozen=True)
class ReinforceConfig:
    """Hyper-parameters of the REINFORCE update (names after Spinning Up's VPG)."""

    lr: float = 1e-3
    """Adam step size of the policy."""
    gamma: float = 0.99
    """Discount factor of the reward-to-go (GAE lambda is 1)."""
    baseline: bool = True
    """Subtract a learned value baseline b(s) = V(s) (also the bootstrap at cut episodes); False: b = 0."""
    vf_lr: float = 1e-3
    """Adam step size of the baseline's regression."""
    vf_iters: int = 80
    """Full-batch Adam steps of the baseline's regression on each batch (after the policy step)."""
    normalize_advantages: bool = True
    """Standardise G_t - b(s_t) over the batch (a scale the step size would absorb, and a second baseline)."""
    ent_coef: float = 0.0
    """Weight of the entropy bonus."""
    max_grad_norm: float = 0.0
    """Global gradient-norm clip of the policy step; 0 disables."""

    def __post_init__(self) -> None:
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"reinforce.gamma must be in (0, 1], got {self.gamma}")
        for key in ("lr", "vf_lr"):
            value = getattr(self, key)
            if not value > 0 or not math.isfinite(value):
                raise ValueError(f"reinforce.{key} must be a finite number > 0, got {value}")
        if self.vf_iters < 1:
            raise ValueError(f"reinforce.vf_iters must be >= 1, got {self.vf_iters}")
        if self.ent_coef < 0:
            raise ValueError(f"reinforce.ent_coef must be >= 0, got {self.ent_coef}")
        if self.max_grad_norm < 0:
            raise ValueError(f"reinforce.max_grad_norm must be >= 0 (0 disables), got {self.max_grad_norm}")


def reward_to_go(rewards: np.ndarray, terminated: np.ndarray, truncated: np.ndarray, gamma: float,
                 next_values: np.ndarray | None = None) -> np.ndarray:
    """G_t = r_t + gamma * G_{t+1} within an episode of time-major (T, M) arrays.

    Where the sum stops without a terminal state (a time-limit truncation, or the fragment's last step),
    it is completed by ``gamma * next_values[t]`` = gamma * V(s'_t) (0 when ``next_values`` is None).
    ``gae(rewards, V(s), V(s'), terminated, truncated, gamma, 1) + V(s)`` equals this, since the deltas telescope
    where s'_t = s_{t+1} (inside an episode); that is how the learner builds REINFORCE's batches.
    """
    r = np.asarray(rewards, np.float64)
    term = np.asarray(terminated, bool)
    cut = np.asarray(truncated, bool) & ~term
    boot = np.zeros_like(r) if next_values is None else np.asarray(next_values, np.float64)
    out = np.zeros_like(r)
    running = boot[-1] * ~term[-1]
    for t in range(r.shape[0] - 1, -1, -1):
        if t < r.shape[0] - 1:
            running = np.where(term[t], 0.0, np.where(cut[t], boot[t], running))
        running = r[t] + gamma * running
        out[t] = running
    return out.astype(np.float32)


def policy_gradient_loss(log_probs: torch.Tensor, advantages: torch.Tensor) -> torch.Tensor:
    """L(theta) = -mean_n log pi_theta(a_n | s_n) * A_n, A_n = G_n - b(s_n) held constant.

    -grad L is the REINFORCE estimator averaged over the batch's N transitions (the lecture's 1/N over
    trajectories times the number of trajectories per transition; the step size absorbs the constant).
    """
    return -(log_probs * advantages.detach()).mean()


def baseline_loss(values: torch.Tensor, returns: torch.Tensor) -> torch.Tensor:
    """Regression of the baseline on the reward-to-go: mean (V_phi(s_n) - G_n)^2."""
    return ((values - returns) ** 2).mean()


class REINFORCE:
    """REINFORCE update on an :class:`ActorCritic` (the critic is the baseline); ``update(batch) -> metrics``.

    One Adam optimiser with two parameter groups (policy at ``lr``, baseline at ``vf_lr``), so that one
    ``optimizer`` state travels in checkpoints; each step touches only the group whose gradients it set.
    """

    def __init__(self, policy: ActorCritic, config: ReinforceConfig = ReinforceConfig()) -> None:
        self.policy = policy
        self.config = config
        self.actor_params = [p for n, p in policy.named_parameters() if not n.startswith("critic")]
        groups = [{"params": self.actor_params, "lr": config.lr}]
        if config.baseline:
            groups.append({"params": list(policy.critic.parameters()), "lr": config.vf_lr})
        else:                      # b = 0: V(s) is exactly 0 wherever the learner asks the critic
            with torch.no_grad():
                last = policy.critic[-1]
                last.weight.zero_()
                last.bias.zero_()
            policy.critic.requires_grad_(False)
        self.optimizer = adam(groups, eps=1e-5)

    def policy_loss(self, x: torch.Tensor, actions: torch.Tensor, advantages: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(policy-gradient loss, mean entropy, log-probabilities) on normalised observations ``x``."""
        dist = self.policy.distribution(x)
        lp = self.policy.log_prob(dist, actions)
        return policy_gradient_loss(lp, advantages), self.policy.entropy(dist).mean(), lp

    def update(self, batch: Batch) -> dict[str, float]:
        """One policy-gradient step on ``batch``, then the baseline's regression on its reward-to-go."""
        cfg, pol = self.config, self.policy
        x, device = pol.normalize(batch.obs), pol.device
        acts, adv, old_lp, ret, old_v = (torch.as_tensor(a, device=device) for a in (
            batch.actions, batch.advantages, batch.log_probs, batch.returns, batch.values))
        if cfg.normalize_advantages:
            adv = standardize_advantages(adv)
        pl, ent, _ = self.policy_loss(x, acts, adv)
        self.optimizer.zero_grad(set_to_none=True)
        (pl - cfg.ent_coef * ent).backward()
        norm_cap = cfg.max_grad_norm if cfg.max_grad_norm > 0 else float("inf")
        grad_norm = nn.utils.clip_grad_norm_(self.actor_params, norm_cap)
        self.optimizer.step()
        out = {"policy_loss": pl.item(), "entropy": ent.item(), "grad_norm": float(grad_norm)}
        with torch.no_grad():
            log_ratio = pol.log_prob(pol.distribution(x), acts) - old_lp
            out["approx_kl"] = ((log_ratio.exp() - 1) - log_ratio).mean().item()
        if cfg.baseline:
            for _ in range(cfg.vf_iters):
                vl = baseline_loss(pol.value(x), ret)
                self.optimizer.zero_grad(set_to_none=True)
                vl.backward()
                self.optimizer.step()
            with torch.no_grad():
                out["value_loss"] = baseline_loss(pol.value(x), ret).item()
                out["explained_variance"] = float(1 - (ret - old_v).var() / (ret.var() + 1e-8))
        if not pol.discrete:
            out["log_std"] = float(pol.log_std.mean().item())
        return out
