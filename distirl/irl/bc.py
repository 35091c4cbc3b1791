"""Behavioural cloning (Pomerleau 1991; maximum likelihood on expert state-action pairs), as a
baseline and as a warm start for the GAIL/VAIL policy.

Minimises  L_BC(theta) = -E_(s,a)~expert[log pi_theta(a | s)] - ent_coef H(pi_theta(.|s))
over the actor of an :class:`~distirl.nets.policy.ActorCritic`; the policy's observation
normaliser is first set to the expert's statistics (so a warm-started policy keeps seeing the same
input scale until the running statistics move on).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from distirl.data.demos import Transitions
from distirl.nets.optim import adam
from distirl.nets.policy import ActorCritic


@dataclass(frozen=True)
class BCConfig:
    """Behavioural-cloning optimiser."""

    epochs: int = 50
    """Passes over the expert transitions."""
    minibatch_size: int = 256
    """Transitions per Adam step."""
    lr: float = 1e-3
    """Adam step size."""
    ent_coef: float = 0.0
    """Entropy bonus weight."""
    weight_decay: float = 0.0
    """Adam L2 weight decay."""

    def __post_init__(self) -> None:
        if self.epochs < 0 or self.minibatch_size < 1 or self.lr <= 0:
            raise ValueError("epochs >= 0, minibatch_size >= 1 and lr > 0 are required")


def bc_loss(log_probs: torch.Tensor, entropy: torch.Tensor, ent_coef: float) -> torch.Tensor:
    """-mean log pi(a|s) - ent_coef * mean H."""
    return -log_probs.mean() - ent_coef * entropy.mean()


class BC:
    """Fits an ActorCritic's actor to expert actions by maximum likelihood."""

    def __init__(self, policy: ActorCritic, config: BCConfig = BCConfig(), seed: int = 0) -> None:
        self.policy, self.config = policy, config
        params = [p for n, p in policy.named_parameters() if not n.startswith("critic") and p.requires_grad]
        self.optimizer = adam(params, lr=config.lr, weight_decay=config.weight_decay)
        self.rng = np.random.default_rng(seed)

    def fit(self, expert: Transitions, epochs: int | None = None) -> dict[str, float]:
        """Set the normaliser from the expert observations, then ``epochs`` passes of minibatch steps."""
        pol, cfg = self.policy, self.config
        pol.obs_rms.mean = expert.obs.astype(np.float64).mean(0)
        pol.obs_rms.var = expert.obs.astype(np.float64).var(0)
        pol.obs_rms.count = float(len(expert))
        x = pol.normalize(expert.obs)
        acts = torch.as_tensor(expert.actions)
        losses = []
        for _ in range(cfg.epochs if epochs is None else epochs):
            order = self.rng.permutation(len(expert))
            for s in range(0, len(expert), cfg.minibatch_size):
                idx = torch.as_tensor(order[s:s + cfg.minibatch_size])
                dist = pol.distribution(x[idx])
                loss = bc_loss(pol.log_prob(dist, acts[idx]), pol.entropy(dist), cfg.ent_coef)
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                losses.append(float(loss.detach()))
        with torch.no_grad():
            dist = pol.distribution(x)
            nll = float(-pol.log_prob(dist, acts).mean())
            err = float(((dist.probs.argmax(-1) != acts).float() if pol.discrete
                         else (dist.mean - acts).pow(2).sum(-1)).mean())
        return {"bc_loss": float(np.mean(losses)) if losses else nll, "bc_nll": nll, "bc_action_error": err}
