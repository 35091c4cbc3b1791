"""Soft actor-critic (Haarnoja et al. 2018, "SAC: algorithms and applications"): twin Q with target networks,
a tanh-squashed Gaussian actor and a learned temperature alpha."""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from distirl.nets.device import module_device
from distirl.nets.optim import adam
from distirl.nets.policy import PolicyConfig
from distirl.nets.squashed import SquashedGaussianActor, TwinQ
from distirl.rl.offpolicy_config import OffPolicyConfig, polyak_update


@dataclass(frozen=True)
class SACConfig(OffPolicyConfig):
    """SAC's temperature on top of the shared off-policy settings (defaults: Stable-Baselines3's for MuJoCo)."""

    section: ClassVar[str] = "sac"

    init_alpha: float = 1.0
    """Initial temperature."""
    learn_alpha: bool = True
    """Tune alpha towards ``target_entropy`` (False keeps ``init_alpha``)."""
    target_entropy: float | None = None
    """Entropy target of the temperature loss; None means -dim(A)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.init_alpha <= 0:
            raise ValueError(f"sac.init_alpha must be > 0, got {self.init_alpha}")


def soft_bellman_target(rewards: torch.Tensor, terminated: torch.Tensor, q1_next: torch.Tensor,
                        q2_next: torch.Tensor, next_log_prob: torch.Tensor, alpha: torch.Tensor,
                        gamma: float) -> torch.Tensor:
    """y = r + gamma (1 - d) (min_j Q'_j(s', a') - alpha log pi(a'|s')), a' ~ pi(.|s')."""
    return rewards + gamma * (1.0 - terminated) * (torch.min(q1_next, q2_next) - alpha * next_log_prob)


def critic_loss(q1: torch.Tensor, q2: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """J_Q = 1/2 sum_j E[(Q_j(s, a) - y)^2]."""
    return 0.5 * (nn.functional.mse_loss(q1, target) + nn.functional.mse_loss(q2, target))


def actor_loss(q1_pi: torch.Tensor, q2_pi: torch.Tensor, log_prob: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """J_pi = E[alpha log pi(a|s) - min_j Q_j(s, a)], a ~ pi(.|s) reparameterised."""
    return (alpha * log_prob - torch.min(q1_pi, q2_pi)).mean()


def temperature_loss(log_alpha: torch.Tensor, log_prob: torch.Tensor, target_entropy: float) -> torch.Tensor:
    """J(alpha) = E[-alpha (log pi(a|s) + H_target)], taken in log alpha (SB3's and the authors' form)."""
    return -(log_alpha * (log_prob + target_entropy).detach()).mean()


class SAC:
    """The SAC update on minibatches of tensors ``obs, actions, rewards, next_obs, terminated``."""

    def __init__(self, actor: SquashedGaussianActor, config: SACConfig, policy: PolicyConfig = PolicyConfig(),
                 seed: int = 0, absorbing: bool = False) -> None:
        self.actor, self.config, self.absorbing = actor, config, absorbing
        self.generator = torch.Generator().manual_seed(seed)     # the update's noise, kept in checkpoints
        device = module_device(actor)          # the critics and the temperature live beside the actor
        self.critic = TwinQ(actor.obs_dim + int(absorbing), actor.act_dim, policy).to(device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = torch.tensor(float(torch.log(torch.tensor(config.init_alpha))), requires_grad=True,
                                      device=device)
        self.target_entropy = -float(actor.act_dim) if config.target_entropy is None else config.target_entropy
        self.actor_opt = adam(actor.parameters(), lr=config.lr)
        self.critic_opt = adam(self.critic.parameters(), lr=config.lr)
        self.alpha_opt = adam([self.log_alpha], lr=config.lr)

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.exp().detach()

    def update(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        """One gradient step of temperature, critics and actor, then the target critics' Polyak step.

        With absorbing states the critics see indicator-augmented observations and the actor the env's own; the
        actor and temperature losses skip absorbing rows, and the target after ``s_a`` takes its zero action with
        no entropy term (Q(s_a, 0) = r(s_a, 0) + gamma Q(s_a, 0))."""
        c = self.config
        obs, next_obs, live = b["obs"], b["next_obs"], None
        if self.absorbing:
            live, next_live = b["obs"][:, -1] < 0.5, (b["next_obs"][:, -1] < 0.5).float()
            obs, next_obs = obs[:, :-1], next_obs[:, :-1]
        pi_a, log_prob = self.actor(obs, generator=self.generator)
        policy_lp = log_prob if live is None else log_prob[live]
        metrics: dict[str, float] = {}
        if c.learn_alpha:
            loss_alpha = temperature_loss(self.log_alpha, policy_lp, self.target_entropy)
            self.alpha_opt.zero_grad()
            loss_alpha.backward()
            self.alpha_opt.step()
            metrics["alpha_loss"] = float(loss_alpha.detach())
        alpha = self.alpha
        with torch.no_grad():
            next_a, next_log_prob = self.actor(next_obs, generator=self.generator)
            if live is not None:
                next_a, next_log_prob = next_a * next_live[:, None], next_log_prob * next_live
            q1_next, q2_next = self.critic_target(b["next_obs"], next_a)
            target = soft_bellman_target(b["rewards"], b["terminated"], q1_next, q2_next, next_log_prob, alpha,
                                         c.gamma)
        q1, q2 = self.critic(b["obs"], b["actions"])
        loss_q = critic_loss(q1, q2, target)
        self.critic_opt.zero_grad()
        loss_q.backward()
        self.critic_opt.step()
        self.critic.requires_grad_(False)       # the actor's step moves only the actor
        q1_pi, q2_pi = self.critic(b["obs"], pi_a)
        if live is not None:
            q1_pi, q2_pi = q1_pi[live], q2_pi[live]
        loss_pi = actor_loss(q1_pi, q2_pi, policy_lp, alpha)
        self.actor_opt.zero_grad()
        loss_pi.backward()
        self.actor_opt.step()
        self.critic.requires_grad_(True)
        polyak_update(self.critic_target, self.critic, c.tau)
        metrics.update(critic_loss=float(loss_q.detach()), actor_loss=float(loss_pi.detach()), alpha=float(alpha),
                       q_mean=float(q1.detach().mean()), entropy=float(-policy_lp.detach().mean()))
        return metrics

    def state(self) -> dict[str, Any]:
        """Critics, targets, temperature, the three optimisers and the noise generator (the actor's weights travel
        separately)."""
        return {"critic": self.critic.state_dict(), "critic_target": self.critic_target.state_dict(),
                "log_alpha": self.log_alpha.detach().clone(), "actor_opt": self.actor_opt.state_dict(),
                "critic_opt": self.critic_opt.state_dict(), "alpha_opt": self.alpha_opt.state_dict(),
                "generator": self.generator.get_state()}

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state`."""
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.alpha_opt.load_state_dict(state["alpha_opt"])
        self.generator.set_state(state["generator"])
