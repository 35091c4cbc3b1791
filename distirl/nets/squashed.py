"""Off-policy actor-critic networks: SAC's tanh-squashed Gaussian actor (Haarnoja et al. 2018), TD3's deterministic
tanh actor (Fujimoto et al. 2018) and twin Q critics."""
from __future__ import annotations

import math
from typing import Literal

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.distributions import Normal

from distirl.nets.activations import activation as make_activation
from distirl.nets.device import module_device, to_numpy
from distirl.nets.policy import ActorCritic, PolicyConfig, load_weights

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


def plain_mlp(sizes: list[int], activation: str) -> nn.Sequential:
    """An MLP with torch's default initialisation (as SAC implementations use)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(make_activation(activation))
    return nn.Sequential(*layers)


def tanh_log_det_jacobian(u: torch.Tensor) -> torch.Tensor:
    """log |d tanh(u) / du| = log(1 - tanh(u)^2), summed over the last axis, in the stable form
    2 (log 2 - u - softplus(-2u))."""
    return (2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))).sum(-1)


def check_box_spaces(obs_space: gym.Space, act_space: gym.Space, what: str) -> None:
    """A flat Box observation space and a flat Box action space with finite bounds; ValueError naming ``what``."""
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise ValueError(f"observation space must be a flat Box, got {obs_space}")
    if not isinstance(act_space, gym.spaces.Box) or len(act_space.shape) != 1:
        raise ValueError(f"{what} needs a flat Box action space, got {act_space}")
    if not (np.all(np.isfinite(act_space.low)) and np.all(np.isfinite(act_space.high))):
        raise ValueError(f"{what} needs finite action bounds, got {act_space}")


def register_bounds(module: nn.Module, act_space: gym.spaces.Box) -> None:
    """Buffers ``act_center`` c and ``act_scale`` h of the Box [c - h, c + h] (they travel with the weights)."""
    low, high = np.asarray(act_space.low, np.float32), np.asarray(act_space.high, np.float32)
    module.register_buffer("act_center", torch.as_tensor((high + low) / 2))
    module.register_buffer("act_scale", torch.as_tensor((high - low) / 2))


class NumpyWeights(nn.Module):
    """A module whose whole state (parameters and buffers) travels as numpy arrays: one policy version."""

    def get_weights(self) -> dict[str, np.ndarray]:
        """Parameters and buffers as numpy arrays."""
        return {k: v.detach().cpu().numpy().copy() for k, v in self.state_dict().items()}

    def set_weights(self, weights: dict[str, np.ndarray]) -> None:
        """Load :meth:`get_weights` output; names a missing or misshapen parameter on error."""
        load_weights(self, weights)

    def as_input(self, obs: np.ndarray) -> torch.Tensor:
        """Raw observations as a float32 tensor on the module's device."""
        return torch.as_tensor(obs, dtype=torch.float32, device=module_device(self))


class SquashedGaussianActor(NumpyWeights):
    """pi(a|s): a = c + h * tanh(u), u ~ N(mu(s), sigma(s)), mapped onto the Box [c - h, c + h].

    Exposes the sampler's policy interface (``act``, ``get_weights``, ``set_weights``, ``discrete``, ``act_dim``);
    observations are used raw (no normaliser)."""

    discrete = False

    def __init__(self, obs_space: gym.Space, act_space: gym.Space, config: PolicyConfig = PolicyConfig()) -> None:
        super().__init__()
        check_box_spaces(obs_space, act_space, "a squashed Gaussian policy")
        self.obs_dim, self.act_dim = int(obs_space.shape[0]), int(act_space.shape[0])
        hidden = list(config.hidden)
        self.body = plain_mlp([self.obs_dim, *hidden], config.activation)
        self.body.append(make_activation(config.activation))
        self.mu = nn.Linear(hidden[-1], self.act_dim)
        self.log_std = nn.Linear(hidden[-1], self.act_dim)
        register_bounds(self, act_space)

    def forward(self, obs: torch.Tensor, deterministic: bool = False,
                generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action u = mu + sigma * eps in the env's bounds and its log-probability (B,);
        ``eps`` comes from ``generator`` (torch's global one when None)."""
        h = self.body(obs)
        mu = self.mu(h)
        log_std = torch.clamp(self.log_std(h), LOG_STD_MIN, LOG_STD_MAX)
        dist = Normal(mu, log_std.exp())
        # the noise is drawn on the CPU (the generator's device), so a run draws the same noise on any device
        u = mu if deterministic else mu + dist.stddev * torch.randn(mu.shape, generator=generator).to(mu.device)
        log_prob = dist.log_prob(u).sum(-1) - tanh_log_det_jacobian(u) - torch.log(self.act_scale).sum()
        return self.act_center + self.act_scale * torch.tanh(u), log_prob

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Actions, log-probabilities and (zero) values for a batch of raw observations."""
        a, lp = self(self.as_input(obs), deterministic)
        return to_numpy(a), to_numpy(lp), np.zeros(len(a), np.float32)

    @torch.no_grad()
    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """The actions of ``act(obs, deterministic=True)`` alone: c + h * tanh(mu(s))."""
        mu = self.mu(self.body(self.as_input(obs)))
        return to_numpy(self.act_center + self.act_scale * torch.tanh(mu))


class TwinQ(nn.Module):
    """Two independent Q(s, a) networks; ``forward`` returns both, (B,) each."""

    def __init__(self, obs_dim: int, act_dim: int, config: PolicyConfig = PolicyConfig()) -> None:
        super().__init__()
        sizes = [obs_dim + act_dim, *config.hidden, 1]
        self.q1, self.q2 = plain_mlp(sizes, config.activation), plain_mlp(sizes, config.activation)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([obs, act], -1)
        return self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)

    def first(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Q_1(s, a) alone, (B,) (TD3's actor loss)."""
        return self.q1(torch.cat([obs, act], -1)).squeeze(-1)


class DeterministicActor(NumpyWeights):
    """mu(s) = c + h * tanh(MLP(s)) in the Box [c - h, c + h] (TD3's actor). Sampling adds Gaussian exploration
    noise of standard deviation ``exploration_noise * h`` and clips to the Box; the noise scale is a buffer, so the
    workers get the learner's with the weights.

    Exposes the sampler's policy interface like :class:`SquashedGaussianActor` (zero log-probabilities and values);
    observations are used raw."""

    discrete = False

    def __init__(self, obs_space: gym.Space, act_space: gym.Space, config: PolicyConfig = PolicyConfig(),
                 exploration_noise: float = 0.1) -> None:
        super().__init__()
        check_box_spaces(obs_space, act_space, "a deterministic actor")
        if exploration_noise < 0:
            raise ValueError(f"exploration noise must be >= 0, got {exploration_noise}")
        self.obs_dim, self.act_dim = int(obs_space.shape[0]), int(act_space.shape[0])
        self.body = plain_mlp([self.obs_dim, *config.hidden, self.act_dim], config.activation)
        register_bounds(self, act_space)
        self.register_buffer("exploration_std", exploration_noise * self.act_scale.clone())

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action mu(s), (B, act_dim)."""
        return self.act_center + self.act_scale * torch.tanh(self.body(obs))

    def clip(self, actions: torch.Tensor) -> torch.Tensor:
        """``actions`` clipped to the Box."""
        return torch.clamp(actions, self.act_center - self.act_scale, self.act_center + self.act_scale)

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Actions (mu(s), plus exploration noise unless ``deterministic``), zero log-probabilities and values."""
        a = self(self.as_input(obs))
        if not deterministic:
            a = self.clip(a + self.exploration_std * torch.randn(a.shape).to(a.device))
        zeros = np.zeros(len(a), np.float32)
        return to_numpy(a), zeros, zeros

    @torch.no_grad()
    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """The actions of ``act(obs, deterministic=True)``: mu(s)."""
        return to_numpy(self(self.as_input(obs)))


PolicyKind = Literal["gaussian", "squashed", "deterministic"]
"""Which actor a sampler runs: the on-policy actor-critic, SAC's squashed Gaussian or TD3's deterministic actor."""


def make_policy(obs_space: gym.Space, act_space: gym.Space, config: PolicyConfig,
                kind: PolicyKind = "gaussian") -> ActorCritic | SquashedGaussianActor | DeterministicActor:
    """The policy a sampler or evaluator runs, of ``kind``."""
    if kind == "squashed":
        return SquashedGaussianActor(obs_space, act_space, config)
    if kind == "deterministic":
        return DeterministicActor(obs_space, act_space, config)
    if kind != "gaussian":
        raise ValueError(f"unknown policy kind {kind!r}")
    return ActorCritic(obs_space, act_space, config)
