"""Twin delayed DDPG (Fujimoto et al. 2018, "Addressing function approximation error in actor-critic methods"):
clipped double Q, target policy smoothing, and actor and target updates delayed to every ``policy_delay``-th critic
step; the policy learner of the DAC paper's reference."""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from distirl.nets.device import module_device
from distirl.nets.optim import adam
from distirl.nets.policy import PolicyConfig
from distirl.nets.squashed import DeterministicActor, TwinQ
from distirl.rl.offpolicy_config import OffPolicyConfig, polyak_update


@dataclass(frozen=True)
class TD3Config(OffPolicyConfig):
    """TD3's noise and delay on top of the shared off-policy settings (defaults: the authors' and
    Stable-Baselines3's)."""

    section: ClassVar[str] = "td3"

    lr: float = 1e-3
    """Adam step size of the actor and the critics."""
    policy_noise: float = 0.2
    """Standard deviation of the target policy's smoothing noise, as a fraction of the action half-range."""
    noise_clip: float = 0.5
    """The smoothing noise is clipped to +-noise_clip (same unit)."""
    policy_delay: int = 2
    """One actor step and one Polyak step of the targets per this many critic steps."""
    exploration_noise: float = 0.1
    """Standard deviation of the Gaussian noise the rollout workers add to mu(s), as a fraction of the half-range."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.policy_noise < 0 or self.noise_clip < 0 or self.exploration_noise < 0:
            raise ValueError("td3.policy_noise, td3.noise_clip and td3.exploration_noise must be >= 0")
        if self.policy_delay < 1:
            raise ValueError(f"td3.policy_delay must be >= 1, got {self.policy_delay}")


def smoothed_target_action(mu_next: torch.Tensor, eps: torch.Tensor, sigma: float, c: float,
                           center: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """a' = clip(mu'(s') + h clip(sigma eps, -c, c), low, high), eps ~ N(0, I) (target policy smoothing)."""
    return torch.clamp(mu_next + scale * torch.clamp(sigma * eps, -c, c), center - scale, center + scale)


def clipped_double_q_target(rewards: torch.Tensor, terminated: torch.Tensor, q1_next: torch.Tensor,
                            q2_next: torch.Tensor, gamma: float) -> torch.Tensor:
    """y = r + gamma (1 - d) min_j Q'_j(s', a')."""
    return rewards + gamma * (1.0 - terminated) * torch.min(q1_next, q2_next)


def twin_critic_loss(q1: torch.Tensor, q2: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """J_Q = sum_j E[(Q_j(s, a) - y)^2] (the authors' form)."""
    return nn.functional.mse_loss(q1, target) + nn.functional.mse_loss(q2, target)


def deterministic_actor_loss(q1_pi: torch.Tensor) -> torch.Tensor:
    """J_mu = -E[Q_1(s, mu(s))]."""
    return -q1_pi.mean()


class TD3:
    """The TD3 update on minibatches of tensors ``obs, actions, rewards, next_obs, terminated``."""

    def __init__(self, actor: DeterministicActor, config: TD3Config, policy: PolicyConfig = PolicyConfig(),
                 seed: int = 0, absorbing: bool = False) -> None:
        self.actor, self.config, self.absorbing = actor, config, absorbing
        self.generator = torch.Generator().manual_seed(seed)     # the smoothing noise, kept in checkpoints
        device = module_device(actor)
        self.actor_target = copy.deepcopy(actor).requires_grad_(False)
        self.critic = TwinQ(actor.obs_dim + int(absorbing), actor.act_dim, policy).to(device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = adam(actor.parameters(), lr=config.lr)
        self.critic_opt = adam(self.critic.parameters(), lr=config.lr)
        self.critic_steps = 0

    def update(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        """One critic step; on every ``policy_delay``-th, an actor step and the targets' Polyak step.

        With absorbing states the critics see indicator-augmented observations and the actor the env's own; the
        actor loss skips absorbing rows, and the target after ``s_a`` takes its zero action (Q(s_a, 0) = r(s_a, 0)
        + gamma Q(s_a, 0))."""
        c = self.config
        obs, next_obs, live = b["obs"], b["next_obs"], None
        if self.absorbing:
            live, next_live = b["obs"][:, -1] < 0.5, (b["next_obs"][:, -1] < 0.5).float()
            obs, next_obs = obs[:, :-1], next_obs[:, :-1]
        with torch.no_grad():
            mu_next = self.actor_target(next_obs)
            eps = torch.randn(mu_next.shape, generator=self.generator).to(mu_next.device)
            next_a = smoothed_target_action(mu_next, eps, c.policy_noise, c.noise_clip, self.actor.act_center,
                                            self.actor.act_scale)
            if live is not None:
                next_a = next_a * next_live[:, None]
            q1_next, q2_next = self.critic_target(b["next_obs"], next_a)
            target = clipped_double_q_target(b["rewards"], b["terminated"], q1_next, q2_next, c.gamma)
        q1, q2 = self.critic(b["obs"], b["actions"])
        loss_q = twin_critic_loss(q1, q2, target)
        self.critic_opt.zero_grad()
        loss_q.backward()
        self.critic_opt.step()
        self.critic_steps += 1
        metrics = {"critic_loss": float(loss_q.detach()), "q_mean": float(q1.detach().mean())}
        if self.critic_steps % c.policy_delay == 0:
            self.critic.requires_grad_(False)       # the actor's step moves only the actor
            q1_pi = self.critic.first(b["obs"], self.actor(obs))
            loss_pi = deterministic_actor_loss(q1_pi if live is None else q1_pi[live])
            self.actor_opt.zero_grad()
            loss_pi.backward()
            self.actor_opt.step()
            self.critic.requires_grad_(True)
            polyak_update(self.critic_target, self.critic, c.tau)
            polyak_update(self.actor_target, self.actor, c.tau)
            metrics["actor_loss"] = float(loss_pi.detach())
        return metrics

    def state(self) -> dict[str, Any]:
        """Critics, targets, the two optimisers, the step count and the noise generator (the actor's weights travel
        separately)."""
        return {"critic": self.critic.state_dict(), "critic_target": self.critic_target.state_dict(),
                "actor_target": self.actor_target.state_dict(), "actor_opt": self.actor_opt.state_dict(),
                "critic_opt": self.critic_opt.state_dict(), "critic_steps": self.critic_steps,
                "generator": self.generator.get_state()}

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state`."""
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_target.load_state_dict(state["actor_target"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.critic_steps = int(state["critic_steps"])
        self.generator.set_state(state["generator"])
