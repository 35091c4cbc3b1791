"""Proximal policy optimisation with the clipped surrogate (Schulman et al. 2017)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from distirl.nets.collective import Collective, Solo, my_rows, reduce_gradients, share_mean
from distirl.nets.optim import adam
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
                           clip: float, rows: int | None = None) -> torch.Tensor:
    """L^CLIP = -E[min(rho * A, clip(rho, 1 - eps, 1 + eps) * A)], rho = pi / pi_old; the expectation over
    ``rows`` rows (default: these), of which these are a share (:func:`~distirl.nets.collective.share_mean`)."""
    ratio = torch.exp(log_probs - old_log_probs)
    terms = torch.min(ratio * advantages, torch.clamp(ratio, 1 - clip, 1 + clip) * advantages)
    return -share_mean(terms, rows or len(terms))


def clipped_value_loss(values: torch.Tensor, old_values: torch.Tensor, returns: torch.Tensor,
                       clip: float, rows: int | None = None) -> torch.Tensor:
    """0.5 * E[max((V - R)^2, (V_old + clip(V - V_old, -c, c) - R)^2)]; plain MSE when clip is 0 (``rows`` as in
    :func:`clipped_surrogate_loss`)."""
    terms = (values - returns) ** 2
    if clip > 0:
        terms = torch.max(terms, (old_values + torch.clamp(values - old_values, -clip, clip) - returns) ** 2)
    return 0.5 * share_mean(terms, rows or len(terms))


class PPO:
    """PPO update on an :class:`ActorCritic`; ``update(batch) -> metrics``. In a learner group (``collective``)
    every member holds the whole batch and computes the gradient of its share of each minibatch."""

    def __init__(self, policy: ActorCritic, config: PPOConfig = PPOConfig(), seed: int = 0,
                 collective: Collective = Solo()) -> None:
        self.policy = policy
        self.config = config
        self.collective = collective
        actor_params = [p for n, p in policy.named_parameters() if not n.startswith("critic")]
        self.optimizer = adam(
            [{"params": actor_params}, {"params": policy.critic.parameters(), "weight_decay": config.weight_decay}],
            lr=config.lr, eps=1e-5)
        self.rng = np.random.default_rng(seed)

    def update(self, batch: Batch) -> dict[str, float]:
        """Minibatch epochs of clipped-surrogate updates on ``batch``."""
        cfg, pol = self.config, self.policy
        x, device = pol.normalize(batch.obs), pol.device
        acts, old_lp, adv_all, ret, old_v = (torch.as_tensor(a, device=device) for a in (
            batch.actions, batch.log_probs, batch.advantages, batch.returns, batch.values))
        n = len(batch)
        names = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac")
        stats: dict[str, list[float]] = {k: [] for k in names}
        stopped = False
        params = list(pol.parameters())
        for _ in range(cfg.epochs):
            order = self.rng.permutation(n)
            for start in range(0, n, cfg.minibatch_size):
                rows = order[start:start + cfg.minibatch_size]
                m = len(rows)
                adv = adv_all[torch.as_tensor(rows, device=device)]
                if cfg.normalize_advantages:            # over the whole minibatch, which every member holds
                    adv = standardize_advantages(adv)
                share = my_rows(m, self.collective)
                idx = torch.as_tensor(rows[share], device=device)
                adv = adv[share]
                dist = pol.distribution(x[idx])
                lp = pol.log_prob(dist, acts[idx])
                pl = clipped_surrogate_loss(lp, old_lp[idx], adv, cfg.clip, rows=m)
                vl = clipped_value_loss(pol.value(x[idx]), old_v[idx], ret[idx], cfg.vf_clip, rows=m)
                ent = share_mean(pol.entropy(dist), m)
                loss = pl + cfg.vf_coef * vl - cfg.ent_coef * ent
                self.optimizer.zero_grad()
                loss.backward()
                with torch.no_grad():
                    log_ratio = lp - old_lp[idx]
                    kl = share_mean((log_ratio.exp() - 1) - log_ratio, m)
                    clip_frac = share_mean(((log_ratio.exp() - 1).abs() > cfg.clip).float(), m)
                summed = reduce_gradients(params, self.collective, (pl, vl, ent, kl, clip_frac))
                nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                self.optimizer.step()
                for name, value in zip(names, summed):
                    stats[name].append(value)
            if cfg.target_kl > 0 and np.mean(stats["approx_kl"][-max(1, n // cfg.minibatch_size):]) > cfg.target_kl:
                stopped = True
                break
        out = {k: float(np.mean(v)) for k, v in stats.items()}
        out["early_stop"] = float(stopped)
        if not pol.discrete:
            out["log_std"] = float(pol.log_std.mean().item())
        return out
