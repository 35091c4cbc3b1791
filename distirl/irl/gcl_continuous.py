"""Guided cost learning on continuous tasks (Finn, Levine & Abbeel, ICML 2016) as a reward learner of the policy
learner: a learned reward ``r_psi(s, a)``, the partition function importance-sampled from a mixture of the policy's
samples and the demonstrations, and the policy trained by entropy-regularised RL (PPO with ``ppo.ent_coef``) on
``r_psi``.

The MaxEnt model is taken per transition, ``p(s, a) ~ exp(r_psi(s, a)) / Z``. Each minibatch holds ``n_pi`` policy
transitions and ``n_E`` demonstrations, so it is a sample of the mixture ``mu(a|s) = (n_pi pi(a|s) + n_E
pi_E(a|s)) / (n_pi + n_E)``, where ``pi`` is the current policy and ``pi_E`` a behaviour-cloned Gaussian density of
the demonstrations (fitted once). With :mod:`distirl.irl.gcl`'s estimators on these transitions:

- ``log Z ~ log (1/N) sum_j exp(r_j) / mu_j`` over the minibatch's N = n_pi + n_E transitions;
- ``objective: likelihood``: ``L(psi) = -mean_E r_psi + log Z``;
- ``objective: discriminator`` (the lecture's form): ``D = (exp(r)/Z) / (exp(r)/Z + mu)``, loss
  ``E_E[-log D] + E_pi[-log(1 - D)]``.

The policy's log-probabilities come from the learner (``needs_log_probs``). ``log Z`` couples every row of a
minibatch, so this reward learner does not split over a learner group.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import torch

from distirl.data.demos import Transitions
from distirl.irl.adversarial import AdversarialConfig, AdversarialRewardLearner
from distirl.irl.bc import BC, BCConfig
from distirl.irl.gail import InputNormalizer, encode_actions, expert_statistics, mlp
from distirl.irl.gcl import gcl_discriminator, gcl_discriminator_loss, gcl_reward_loss, log_partition_estimate
from distirl.nets.collective import Collective
from distirl.nets.device import to_numpy
from distirl.nets.optim import adam
from distirl.nets.policy import ActorCritic, PolicyConfig


@dataclass(frozen=True)
class GCLContinuousConfig:
    """Reward network, optimiser and objective of guided cost learning on a continuous task."""

    hidden: tuple[int, ...] = (64, 64)
    """Hidden widths of the reward MLP r_psi([s_norm, a])."""
    activation: Literal["tanh", "relu"] = "tanh"
    """Hidden activation."""
    lr: float = 3e-4
    """Adam step size."""
    minibatch_size: int = 512
    """Policy transitions per step (as many demonstrations are drawn); 0 = the whole batch."""
    objective: Literal["likelihood", "discriminator"] = "discriminator"
    """'likelihood': the importance-sampled MaxEnt loss; 'discriminator': the lecture's D form and its loss."""
    normalize_reward: bool = False
    """Divide rewards by a running standard deviation."""
    obs_clip: float = 10.0
    """Inputs standardised by the demonstrations' statistics, clipped to +-obs_clip."""
    weight_decay: float = 0.0
    """Adam L2 weight decay on the reward network."""
    demo_epochs: int = 10
    """Behaviour-cloning epochs of the demonstrations' density pi_E."""

    def __post_init__(self) -> None:
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ValueError(f"gcl_continuous.hidden must be positive widths, got {self.hidden}")
        if not self.lr > 0 or self.minibatch_size < 0 or self.weight_decay < 0 or self.demo_epochs < 1:
            raise ValueError("gcl_continuous: lr > 0, minibatch_size >= 0, weight_decay >= 0 and demo_epochs >= 1 "
                             "are required")


def mixture_log_prob(log_pi: torch.Tensor, log_pi_demo: torch.Tensor, n_policy: int, n_demo: int) -> torch.Tensor:
    """``log mu = log((n_pi pi + n_E pi_E) / (n_pi + n_E))`` per row, from the two log-densities."""
    w = torch.tensor([math.log(n_policy / (n_policy + n_demo)), math.log(n_demo / (n_policy + n_demo))],
                     dtype=log_pi.dtype, device=log_pi.device)
    return torch.logsumexp(torch.stack([log_pi + w[0], log_pi_demo + w[1]]), dim=0)


def demo_density(expert: Transitions, obs_dim: int, act_dim: int, epochs: int, seed: int) -> ActorCritic:
    """A Gaussian policy behaviour-cloned on the demonstrations: the density pi_E of the sampling mixture."""
    space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
    actions = gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
    torch.manual_seed(seed)
    policy = ActorCritic(space, actions, PolicyConfig(hidden=(64, 64)))
    policy.obs_rms.update(expert.obs)
    BC(policy, BCConfig(epochs=epochs), seed=seed).fit(expert)
    return policy


class GCLContinuous(AdversarialRewardLearner):
    """Guided cost learning's reward r_psi(s, a) as a reward learner (see the module docstring)."""

    needs_log_probs = True

    def __init__(self, *, obs_dim: int, act_dim: int, config: GCLContinuousConfig, expert: Transitions,
                 schedule: AdversarialConfig = AdversarialConfig(), discrete: bool = False, seed: int = 0) -> None:
        if discrete:
            raise ValueError("gcl_continuous needs a Box action space (its demonstration density is a Gaussian)")
        self.demo = demo_density(expert, obs_dim, act_dim, config.demo_epochs, seed)
        torch.manual_seed(seed)
        super().__init__(expert=expert, schedule=schedule, minibatch_size=config.minibatch_size,
                         normalize_reward=config.normalize_reward, seed=seed)
        self.config, self.act_dim = config, act_dim
        self.norm = InputNormalizer(*expert_statistics(expert), config.obs_clip)
        self.net = mlp([obs_dim + act_dim, *config.hidden, 1], config.activation)
        self.optimizer = adam(self.net.parameters(), lr=config.lr, weight_decay=config.weight_decay)

    def join(self, collective: Collective) -> None:
        """One learner only: log Z couples every row of a minibatch."""
        if collective.world_size > 1:
            raise ValueError("gcl_continuous cannot train in a learner group (log Z couples a minibatch's rows)")

    def to(self, device: torch.device) -> None:
        """Move r_psi, the demonstrations' density and the input statistics to ``device``."""
        self.net.to(device)
        self.demo.to(device)
        self.norm.to(device)

    def r(self, obs: np.ndarray, act: np.ndarray) -> torch.Tensor:
        """r_psi(s, a), shape (B,)."""
        x = torch.cat([self.norm(obs), encode_actions(act, self.act_dim, False, self.norm.device)], -1)
        return self.net(x).squeeze(-1)

    def log_mu(self, t: Transitions, n_policy: int, n_demo: int) -> torch.Tensor:
        """log mu(a|s) of the sampling mixture for transitions with the policy's ``log_probs``."""
        if t.log_probs is None:
            raise ValueError("gcl_continuous needs the policy's log-probabilities of both batches (field 'log_probs')")
        with torch.no_grad():
            demo = self.demo
            log_demo = demo.log_prob(demo.distribution(demo.normalize(t.obs)),
                                     torch.as_tensor(t.actions, device=self.norm.device))
        log_pi = torch.as_tensor(t.log_probs, dtype=torch.float32, device=self.norm.device)
        return mixture_log_prob(log_pi, log_demo, n_policy, n_demo)

    def losses(self, policy: Transitions, expert: Transitions) -> tuple[torch.Tensor, torch.Tensor, dict[str, Any]]:
        """(loss, log Z, the parts of D) of one policy and one demonstration minibatch."""
        n_p, n_e = len(policy), len(expert)
        r_p, r_e = self.r(policy.obs, policy.actions), self.r(expert.obs, expert.actions)
        mu_p, mu_e = self.log_mu(policy, n_p, n_e), self.log_mu(expert, n_p, n_e)
        log_z = log_partition_estimate(torch.cat([r_p, r_e]), torch.cat([mu_p, mu_e]))
        if self.config.objective == "likelihood":
            loss = gcl_reward_loss(r_e, torch.cat([r_p, r_e]), torch.cat([mu_p, mu_e]))
        else:
            loss = gcl_discriminator_loss(r_e, mu_e, r_p, mu_p, log_z)
        return loss, log_z, {"r_p": r_p, "r_e": r_e, "mu_p": mu_p, "mu_e": mu_e}

    def train_step(self, policy: Transitions, expert: Transitions, weight: float = 1.0) -> dict[str, float]:
        """One Adam step on the configured objective."""
        loss, log_z, _ = self.losses(policy, expert)
        return self.descend(loss, self.optimizer, weight, log_z=log_z.detach())

    @torch.no_grad()
    def evaluate(self, policy: Transitions, expert: Transitions) -> dict[str, float]:
        """Accuracies of the lecture's D (log Z from the whole batch and the demonstrations), and log Z."""
        _, log_z, p = self.losses(policy, expert)
        d_e, d_p = gcl_discriminator(p["r_e"], p["mu_e"], log_z), gcl_discriminator(p["r_p"], p["mu_p"], log_z)
        return {"expert_acc": float((d_e > 0.5).float().mean()), "policy_acc": float((d_p < 0.5).float().mean()),
                "log_z": float(log_z)}

    @torch.no_grad()
    def raw_reward(self, obs: np.ndarray, act: np.ndarray, next_obs: np.ndarray, done: np.ndarray) -> np.ndarray:
        """r_psi(s, a) of each transition, shape (B,)."""
        return to_numpy(self.r(obs, act)).astype(np.float32)

    def network_state(self) -> dict[str, Any]:
        """r_psi, its optimiser and the demonstrations' density."""
        return {"net": self.net.state_dict(), "optimizer": self.optimizer.state_dict(),
                "demo": self.demo.get_weights()}

    def load_network_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`network_state`."""
        self.net.load_state_dict(state["net"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.demo.set_weights(state["demo"])
