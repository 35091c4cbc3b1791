"""AIRL with a state-only reward head (Fu, Luo & Levine 2018, "Learning Robust Rewards with
Adversarial Inverse Reinforcement Learning").

The discriminator has the structured form
    D(s, a, s') = exp f(s, a, s') / (exp f(s, a, s') + pi(a | s)),
    f(s, a, s') = g(s) + gamma (1 - done) h(s') - h(s),
where g is the state-only reward approximator and h a potential-based shaping term, so its logit
is ``f - log pi(a|s)``. Sign convention (the paper's, *opposite* to GAIL here): D is the probability
that the transition came from the **expert**; the loss is BCE with expert label 1 and policy label 0.
Rewards (larger = more expert-like): ``f`` = f(s, a, s') (the shaped reward, default), ``g`` =
g(s) (the recovered, disentangled reward), or ``softplus_f`` = log(1 + exp f) = -log(1 - D) at
pi = 1 (always positive, like GAIL's -log D: on tasks that terminate, f and g, which take either
sign, teach the policy to end episodes early once the discriminator wins). The policy's log-probabilities
of both batches are needed at update time (``needs_log_probs``); the caller supplies them.

``done`` is ``terminated``: a time-limit truncation is not a terminal state, so h(s') still counts
there. The same flags reach f when the discriminator trains and when it relabels (see
:mod:`distirl.irl.adversarial`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F

from distirl.data.demos import Transitions
from distirl.irl.adversarial import AdversarialConfig, AdversarialRewardLearner
from distirl.irl.gail import InputNormalizer, expert_statistics, mlp
from distirl.nets.device import to_numpy
from distirl.nets.optim import adam


@dataclass(frozen=True)
class AIRLConfig:
    """Reward and shaping networks, discount and reward form."""

    hidden: tuple[int, ...] = (64, 64)
    """Hidden widths of g and of h."""
    activation: Literal["tanh", "relu"] = "relu"
    """Hidden activation."""
    gamma: float = 0.99
    """Discount of the shaping term (match the policy optimiser's)."""
    lr: float = 3e-4
    """Adam step size."""
    minibatch_size: int = 0
    """Policy transitions per step; 0 = full batch."""
    reward_form: Literal["f", "g", "softplus_f"] = "f"
    """Policy reward: the shaped f(s, a, s'), the state-only g(s), or softplus(f) (positive)."""
    normalize_reward: bool = False
    """Divide rewards by a running standard deviation."""
    obs_clip: float = 10.0
    """Inputs standardised by expert statistics, clipped to +-obs_clip."""

    def __post_init__(self) -> None:
        if not 0.0 < self.gamma <= 1.0 or self.lr <= 0 or self.minibatch_size < 0:
            raise ValueError("gamma in (0, 1], lr > 0 and minibatch_size >= 0 are required")


def shaped_reward(g_s: torch.Tensor, h_s: torch.Tensor, h_next: torch.Tensor, done: torch.Tensor,
                  gamma: float) -> torch.Tensor:
    """f(s, a, s') = g(s) + gamma (1 - done) h(s') - h(s)."""
    return g_s + gamma * (1.0 - done) * h_next - h_s


def airl_logits(f: torch.Tensor, log_pi: torch.Tensor) -> torch.Tensor:
    """Logit of D = exp f / (exp f + pi): log D - log(1 - D) = f - log pi."""
    return f - log_pi


def airl_loss(expert_logits: torch.Tensor, policy_logits: torch.Tensor) -> torch.Tensor:
    """BCE with expert label 1 and policy label 0."""
    return (F.binary_cross_entropy_with_logits(expert_logits, torch.ones_like(expert_logits))
            + F.binary_cross_entropy_with_logits(policy_logits, torch.zeros_like(policy_logits)))


class AIRL(AdversarialRewardLearner):
    """AIRL discriminator with a state-only reward g(s) and shaping h(s)."""

    needs_log_probs = True

    def __init__(self, *, obs_dim: int, act_dim: int, config: AIRLConfig, expert: Transitions,
                 schedule: AdversarialConfig = AdversarialConfig(), discrete: bool = False, seed: int = 0) -> None:
        torch.manual_seed(seed)
        super().__init__(expert=expert, schedule=schedule, minibatch_size=config.minibatch_size,
                         normalize_reward=config.normalize_reward, seed=seed)
        self.config = config
        self.norm = InputNormalizer(*expert_statistics(expert), config.obs_clip)
        self.g = mlp([obs_dim, *config.hidden, 1], config.activation)
        self.h = mlp([obs_dim, *config.hidden, 1], config.activation)
        self.optimizer = adam([*self.g.parameters(), *self.h.parameters()], lr=config.lr)

    def to(self, device: torch.device) -> None:
        """Move g, h and the input statistics to ``device``."""
        self.g.to(device)
        self.h.to(device)
        self.norm.to(device)

    def f(self, obs: np.ndarray, next_obs: np.ndarray, done: np.ndarray) -> torch.Tensor:
        """f(s, a, s') for a batch, shape (B,); ``done`` is ``terminated``."""
        x, xn = self.norm(obs), self.norm(next_obs)
        d = torch.as_tensor(np.asarray(done, np.float32), device=self.norm.device)
        return shaped_reward(self.g(x).squeeze(-1), self.h(x).squeeze(-1), self.h(xn).squeeze(-1), d,
                             self.config.gamma)

    @torch.no_grad()
    def raw_reward(self, obs: np.ndarray, act: np.ndarray, next_obs: np.ndarray, done: np.ndarray) -> np.ndarray:
        """f(s, a, s'), g(s) or softplus(f) (per ``reward_form``), shape (B,)."""
        if self.config.reward_form == "g":
            r = self.g(self.norm(obs)).squeeze(-1)
        elif self.config.reward_form == "softplus_f":
            r = F.softplus(self.f(obs, next_obs, done))
        else:
            r = self.f(obs, next_obs, done)
        return to_numpy(r).astype(np.float32)

    def logits(self, t: Transitions) -> torch.Tensor:
        """Logit of D(s, a, s') = f - log pi(a|s) for transitions with ``log_probs``, shape (B,)."""
        if t.log_probs is None:
            raise ValueError("AIRL needs the policy's log-probabilities of both batches (field 'log_probs')")
        log_pi = torch.as_tensor(t.log_probs, dtype=torch.float32, device=self.norm.device)
        return airl_logits(self.f(t.obs, t.next_obs, t.done), log_pi)

    def train_step(self, policy: Transitions, expert: Transitions, weight: float = 1.0) -> dict[str, float]:
        """One BCE step, expert label 1 and policy label 0."""
        out = self.descend(airl_loss(self.logits(expert), self.logits(policy)), self.optimizer, weight)
        return out

    @torch.no_grad()
    def evaluate(self, policy: Transitions, expert: Transitions) -> dict[str, float]:
        """Expert accuracy = P(D > 0.5 on expert), policy accuracy = P(D < 0.5 on policy)."""
        return {"expert_acc": float((self.expert_rows(self.logits, expert) > 0).float().mean()),
                "policy_acc": float((self.over_rows(self.logits, policy) < 0).float().mean())}

    def network_state(self) -> dict[str, Any]:
        """g, h and their optimiser."""
        return {"g": self.g.state_dict(), "h": self.h.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_network_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`network_state`."""
        self.g.load_state_dict(state["g"])
        self.h.load_state_dict(state["h"])
        self.optimizer.load_state_dict(state["optimizer"])
