"""Proximal policy optimisation with the clipped surrogate (Schulman et al. 2017)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from distirl.nets.policy import ActorCritic
from distirl.rl.gae import standardize_advantages
from distirl.types import Batch


@dataclass(frozen=True)
class PPOConfig:
    """Hyper-parameters of the PPO update."""

    lr: float = 3e-4
    """Adam step size."""
    gamma: float = 0.99
    """Discount factor."""
    lam: float = 0.95
    """GAE lambda."""
    clip: float = 0.2
    """Surrogate clip range epsilon."""
    vf_clip: float = 0.2
    """Value clip range around the old values; 0 disables value clipping."""
    vf_coef: float = 0.5
    """Weight of the value loss."""
    ent_coef: float = 0.0
    """Weight of the entropy bonus."""
    epochs: int = 10
    """Passes over each batch."""
    minibatch_size: int = 64
    """Transitions per gradient step."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    normalize_advantages: bool = True
    """Standardise advantages per minibatch."""
    target_kl: float = 0.0
    """Stop the epochs early when the approximate KL exceeds this; 0 disables."""
    weight_decay: float = 0.0
    """L2 penalty on the critic's weights (the GAIL seed used 1e-3)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.gamma <= 1.0 or not 0.0 <= self.lam <= 1.0:
            raise ValueError(f"ppo.gamma must be in (0, 1] and ppo.lam in [0, 1], got {self.gamma}, {self.lam}")
        if self.epochs < 1 or self.minibatch_size < 1:
            raise ValueError("ppo.epochs and ppo.minibatch_size must be >= 1")
        if self.clip <= 0 or self.lr <= 0:
            raise ValueError("ppo.clip and ppo.lr must be > 0")


def clipped_surrogate_loss(log_probs: torch.Tensor, old_log_probs: torch.Tensor, advantages: torch.Tensor,
                           clip: float) -> torch.Tensor:
    """L^CLIP = -E[min(rho * A, clip(rho, 1 - eps, 1 + eps) * A)], rho = pi / pi_old."""
    ratio = torch.exp(log_probs - old_log_probs)
    return -torch.min(ratio * advantages, torch.clamp(ratio, 1 - clip, 1 + clip) * advantages).mean()


def clipped_value_loss(values: torch.Tensor, old_values: torch.Tensor, returns: torch.Tensor,
                       clip: float) -> torch.Tensor:
    """0.5 * E[max((V - R)^2, (V_old + clip(V - V_old, -c, c) - R)^2)]; plain MSE when clip is 0."""
    unclipped = (values - returns) ** 2
    if clip <= 0:
        return 0.5 * unclipped.mean()
    clipped = (old_values + torch.clamp(values - old_values, -clip, clip) - returns) ** 2
    return 0.5 * torch.max(unclipped, clipped).mean()


class PPO:
    """PPO update on an :class:`ActorCritic`; ``update(batch) -> metrics``."""

    def __init__(self, policy: ActorCritic, config: PPOConfig = PPOConfig(), seed: int = 0) -> None:
        self.policy = policy
        self.config = config
        actor_params = [p for n, p in policy.named_parameters() if not n.startswith("critic")]
        self.optimizer = torch.optim.Adam(
            [{"params": actor_params}, {"params": policy.critic.parameters(), "weight_decay": config.weight_decay}],
            lr=config.lr, eps=1e-5)
        self.rng = np.random.default_rng(seed)

    def update(self, batch: Batch) -> dict[str, float]:
        """Minibatch epochs of clipped-surrogate updates on ``batch``."""
        cfg, pol = self.config, self.policy
        x = pol.normalize(batch.obs)
        acts = torch.as_tensor(batch.actions)
        old_lp = torch.as_tensor(batch.log_probs)
        adv_all = torch.as_tensor(batch.advantages)
        ret = torch.as_tensor(batch.returns)
        old_v = torch.as_tensor(batch.values)
        n = len(batch)
        names = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac")
        stats: dict[str, list[float]] = {k: [] for k in names}
        stopped = False
        for _ in range(cfg.epochs):
            order = self.rng.permutation(n)
            for start in range(0, n, cfg.minibatch_size):
                idx = torch.as_tensor(order[start:start + cfg.minibatch_size])
                dist = pol.distribution(x[idx])
                lp = pol.log_prob(dist, acts[idx])
                adv = adv_all[idx]
                if cfg.normalize_advantages:
                    adv = standardize_advantages(adv)
                pl = clipped_surrogate_loss(lp, old_lp[idx], adv, cfg.clip)
                vl = clipped_value_loss(pol.value(x[idx]), old_v[idx], ret[idx], cfg.vf_clip)
                ent = pol.entropy(dist).mean()
                loss = pl + cfg.vf_coef * vl - cfg.ent_coef * ent
                self.optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(pol.parameters(), cfg.max_grad_norm)
                self.optimizer.step()
                with torch.no_grad():
                    log_ratio = lp - old_lp[idx]
                    kl = ((log_ratio.exp() - 1) - log_ratio).mean().item()
                    stats["approx_kl"].append(kl)
                    stats["clip_frac"].append(((log_ratio.exp() - 1).abs() > cfg.clip).float().mean().item())
                stats["policy_loss"].append(pl.item())
                stats["value_loss"].append(vl.item())
                stats["entropy"].append(ent.item())
            if cfg.target_kl > 0 and np.mean(stats["approx_kl"][-max(1, n // cfg.minibatch_size):]) > cfg.target_kl:
                stopped = True
                break
        out = {k: float(np.mean(v)) for k, v in stats.items()}
        out["early_stop"] = float(stopped)
        if not pol.discrete:
            out["log_std"] = float(pol.log_std.mean().item())
        return out
