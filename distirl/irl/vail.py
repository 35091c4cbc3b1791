"""VAIL: GAIL with a variational discriminator bottleneck (Peng et al. 2018, "Variational
Discriminator Bottleneck: Improving Imitation Learning, Inverse RL, and GANs by Constraining
Information Flow").

An encoder E(z | s, a) = N(mu, diag(exp(logvar))) feeds a discriminator D(z); the discriminator
minimises the Lagrangian
    L(D, E, beta) = E_pi,z[-log D(z)] + E_E,z[-log(1 - D(z))] + beta (E_mix[KL(E(z|x) || N(0, I))] - I_c)
with the KL averaged over the half-half mixture of policy and expert samples, and beta follows dual
gradient ascent, beta <- max(0, beta + alpha_beta (KL - I_c)), after every discriminator step and
*kept across updates* (the seed passed beta = 0 into every call, so its beta never moved).
Sign convention and reward forms as in :mod:`distirl.irl.gail` (D = P(policy), r = -log D or -logit);
rewards use the encoder mean mu (no sampling noise). The schedule and relabelling are
:class:`~distirl.irl.adversarial.AdversarialRewardLearner`'s.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from distirl.data.demos import Transitions
from distirl.irl.adversarial import AdversarialConfig, AdversarialRewardLearner
from distirl.irl.gail import (
    InputNormalizer,
    accuracies,
    discriminator_loss,
    encode_actions,
    expert_statistics,
    gail_reward,
    mlp,
)
from distirl.nets.activations import activation as make_activation
from distirl.nets.device import to_numpy
from distirl.nets.optim import adam


@dataclass(frozen=True)
class VAILConfig:
    """Bottleneck, dual step and network (defaults after the seed: hidden 100, z 4, I_c 0.5, alpha_beta 1e-4)."""

    hidden: int = 100
    """Width of the encoder's and the discriminator head's hidden layer."""
    z_size: int = 4
    """Dimension of the latent z."""
    i_c: float = 0.5
    """Information constraint I_c on the mean KL."""
    alpha_beta: float = 1e-4
    """Dual step size of beta."""
    beta_init: float = 0.0
    """Initial beta."""
    lr: float = 3e-4
    """Adam step size."""
    minibatch_size: int = 0
    """Policy transitions per gradient step; 0 = full batch."""
    reward_form: Literal["neg_log_d", "logit"] = "neg_log_d"
    """Reward as a function of D (see :mod:`distirl.irl.gail`)."""
    normalize_reward: bool = False
    """Divide rewards by a running standard deviation."""
    obs_clip: float = 10.0
    """Inputs standardised by expert statistics, clipped to +-obs_clip."""

    def __post_init__(self) -> None:
        if self.hidden < 1 or self.z_size < 1 or self.lr <= 0 or self.minibatch_size < 0:
            raise ValueError("hidden, z_size >= 1, lr > 0 and minibatch_size >= 0 are required")
        if self.i_c < 0 or self.alpha_beta < 0 or self.beta_init < 0:
            raise ValueError("i_c, alpha_beta and beta_init must be >= 0")


def gaussian_kl_standard(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, diag(exp(logvar))) || N(0, I)) per row: 0.5 sum(mu^2 + exp(logvar) - logvar - 1)."""
    return 0.5 * (mu.pow(2) + logvar.exp() - logvar - 1).sum(-1)


def beta_dual_update(beta: float, kl: float, i_c: float, alpha_beta: float) -> float:
    """Dual gradient ascent on the Lagrange multiplier: max(0, beta + alpha_beta (KL - I_c))."""
    return max(0.0, beta + alpha_beta * (kl - i_c))


def bottleneck_loss(policy_logits: torch.Tensor, expert_logits: torch.Tensor, kl_policy: torch.Tensor,
                    kl_expert: torch.Tensor, beta: float, i_c: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(Lagrangian L(D, E, beta), mixture KL) for one minibatch."""
    kl = 0.5 * (kl_policy.mean() + kl_expert.mean())
    return discriminator_loss(policy_logits, expert_logits) + beta * (kl - i_c), kl


class VDB(nn.Module):
    """Encoder x -> (mu, logvar) and discriminator head z -> logit."""

    def __init__(self, in_dim: int, hidden: int, z_size: int) -> None:
        super().__init__()
        self.body = nn.Sequential(nn.Linear(in_dim, hidden), make_activation("tanh"))
        self.mu = nn.Linear(hidden, z_size)
        self.logvar = nn.Linear(hidden, z_size)
        self.head = mlp([z_size, hidden, 1], "tanh")

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Posterior mean and log-variance."""
        h = self.body(x)
        return self.mu(h), self.logvar(h)

    def forward(self, x: torch.Tensor, sample: bool = True) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(logit of D(z), mu, logvar), z reparameterised (or z = mu when ``sample`` is False)."""
        mu, logvar = self.encode(x)
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar) if sample else mu
        return self.head(z).squeeze(-1), mu, logvar


class VAIL(AdversarialRewardLearner):
    """Variational discriminator bottleneck as a reward learner; ``beta`` persists across updates."""

    def __init__(self, *, obs_dim: int, act_dim: int, config: VAILConfig, expert: Transitions,
                 schedule: AdversarialConfig = AdversarialConfig(), discrete: bool = False, seed: int = 0) -> None:
        torch.manual_seed(seed)
        super().__init__(expert=expert, schedule=schedule, minibatch_size=config.minibatch_size,
                         normalize_reward=config.normalize_reward, seed=seed)
        self.config, self.act_dim, self.discrete = config, act_dim, discrete
        self.norm = InputNormalizer(*expert_statistics(expert), config.obs_clip)
        self.net = VDB(obs_dim + act_dim, config.hidden, config.z_size)
        self.optimizer = adam(self.net.parameters(), lr=config.lr)
        self.beta = float(config.beta_init)

    def inputs(self, obs: np.ndarray, act: np.ndarray) -> torch.Tensor:
        """[normalised obs, action features]."""
        return torch.cat([self.norm(obs), encode_actions(act, self.act_dim, self.discrete, self.norm.device)], -1)

    def to(self, device: torch.device) -> None:
        """Move the bottleneck and the input statistics to ``device``."""
        self.net.to(device)
        self.norm.to(device)

    @torch.no_grad()
    def raw_reward(self, obs: np.ndarray, act: np.ndarray, next_obs: np.ndarray, done: np.ndarray) -> np.ndarray:
        """Imitation reward from D(mu(s, a)), shape (B,)."""
        logits, _, _ = self.net(self.inputs(obs, act), sample=False)
        return to_numpy(gail_reward(logits, self.config.reward_form)).astype(np.float32)

    def train_step(self, policy: Transitions, expert: Transitions, weight: float = 1.0) -> dict[str, float]:
        """One Lagrangian step, then the dual step on beta (from the whole minibatch's KL: the same beta on every
        member of a learner group)."""
        cfg = self.config
        lp, mu_p, lv_p = self.net(self.inputs(policy.obs, policy.actions))
        le, mu_e, lv_e = self.net(self.inputs(expert.obs, expert.actions))
        loss, kl = bottleneck_loss(lp, le, gaussian_kl_standard(mu_p, lv_p), gaussian_kl_standard(mu_e, lv_e),
                                   self.beta, cfg.i_c)
        out = self.descend(loss, self.optimizer, weight, kl=kl.detach())
        self.beta = beta_dual_update(self.beta, out["kl"], cfg.i_c, cfg.alpha_beta)
        return out

    def pass_metrics(self, train: dict[str, float], evaluation: dict[str, float]) -> dict[str, float]:
        """The evaluation's accuracies, the pass's mean loss and training KL, and beta after it."""
        return evaluation | train | {"beta": self.beta}

    @torch.no_grad()
    def evaluate(self, policy: Transitions, expert: Transitions) -> dict[str, float]:
        """Expert and policy accuracies of D at the encoder means, the mixture KL and beta."""
        def logit_and_kl(t: Transitions) -> torch.Tensor:
            logits, mu, logvar = self.net(self.inputs(t.obs, t.actions), sample=False)
            return torch.stack([logits, gaussian_kl_standard(mu, logvar)], -1)
        p, e = self.over_rows(logit_and_kl, policy), self.expert_rows(logit_and_kl, expert)
        ea, pa = accuracies(p[:, 0], e[:, 0])
        kl = 0.5 * (p[:, 1].mean() + e[:, 1].mean())
        return {"expert_acc": ea, "policy_acc": pa, "kl": float(kl), "beta": self.beta}

    def network_state(self) -> dict[str, Any]:
        """Encoder, head, optimiser and beta."""
        return {"net": self.net.state_dict(), "optimizer": self.optimizer.state_dict(), "beta": self.beta}

    def load_network_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`network_state`."""
        self.net.load_state_dict(state["net"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.beta = float(state["beta"])
