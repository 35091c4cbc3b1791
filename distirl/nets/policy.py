"""Actor-critic networks: Gaussian heads for Box action spaces, categorical for Discrete, plus a
running observation normaliser whose statistics travel with the weights."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical, Normal

from distirl.nets.activations import activation as make_activation
from distirl.nets.device import module_device, to_numpy

HALF_LOG_2PI = 0.5 * float(np.log(2 * np.pi))


@dataclass(frozen=True)
class PolicyConfig:
    """Network shape of the actor and the critic."""

    hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths, shared by actor and critic (separate networks)."""
    activation: Literal["tanh", "relu"] = "tanh"
    """Hidden activation."""
    init_log_std: float = 0.0
    """Initial log standard deviation of the Gaussian policy."""
    learn_log_std: bool = True
    """Learn the state-independent log-std (False keeps it fixed, as the GAIL seed did)."""
    obs_clip: float = 10.0
    """Normalised observations are clipped to +-obs_clip."""
    normalize_obs: bool = True
    """Keep running mean/variance of observations and normalise inputs with them."""

    def __post_init__(self) -> None:
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ValueError(f"policy.hidden must be positive widths, got {self.hidden}")


class RunningMeanStd:
    """Running mean and variance by the parallel (Chan et al.) update, float64."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.mean = np.zeros(shape, np.float64)
        self.var = np.ones(shape, np.float64)
        self.count = 1e-4

    def update(self, x: np.ndarray) -> None:
        """Fold a batch ``x`` of shape (N, *shape) into the statistics."""
        x = np.asarray(x, np.float64).reshape(-1, *self.mean.shape)
        if len(x) == 0:
            return
        b_mean, b_var, b_count = x.mean(0), x.var(0), len(x)
        delta = b_mean - self.mean
        total = self.count + b_count
        self.mean = self.mean + delta * b_count / total
        m2 = self.var * self.count + b_var * b_count + delta**2 * self.count * b_count / total
        self.var = m2 / total
        self.count = total

    def state(self) -> dict[str, np.ndarray]:
        """Statistics as arrays (for weights messages and checkpoints)."""
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": np.array(self.count)}

    def load(self, state: dict[str, np.ndarray]) -> None:
        """Restore statistics from :meth:`state`."""
        self.mean = np.array(state["mean"], np.float64)
        self.var = np.array(state["var"], np.float64)
        self.count = float(state["count"])


def gaussian_log_prob(mean: torch.Tensor, log_std: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """log N(a; mu, diag(sigma^2)) = sum_i [-(a_i - mu_i)^2 / (2 sigma_i^2) - log sigma_i - log(2 pi) / 2], (N,)."""
    z = (actions - mean) * torch.exp(-log_std)
    return (-0.5 * z.square() - log_std).sum(-1) - HALF_LOG_2PI * mean.shape[-1]


def gaussian_entropy(log_std: torch.Tensor) -> torch.Tensor:
    """H(N(mu, diag(sigma^2))) = sum_i [log sigma_i + (1 + log(2 pi)) / 2], a scalar (the same for every mu)."""
    return (log_std + 0.5 + HALF_LOG_2PI).sum()


def categorical_log_prob_entropy(logits: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """log pi(a) and H(pi) = -sum_a pi(a) log pi(a) of softmax(logits), each (N,)."""
    log_pi = torch.log_softmax(logits, -1)
    return log_pi.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1), -(log_pi.exp() * log_pi).sum(-1)


def gaussian_kl(mean_old: torch.Tensor, log_std_old: torch.Tensor, mean: torch.Tensor,
                log_std: torch.Tensor) -> torch.Tensor:
    """KL(N(mu_old, sigma_old^2) || N(mu, sigma^2)) = sum_i [log(sigma_i / sigma_old_i)
    + (sigma_old_i^2 + (mu_old_i - mu_i)^2) / (2 sigma_i^2) - 1/2], (N,)."""
    z = (mean_old - mean) * torch.exp(-log_std)
    return (log_std - log_std_old + 0.5 * (torch.exp(2 * (log_std_old - log_std)) + z.square()) - 0.5).sum(-1)


def categorical_kl(logits_old: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    """KL(pi_old || pi) = sum_a pi_old(a) (log pi_old(a) - log pi(a)) of softmax(logits_old), softmax(logits), (N,)."""
    log_old = torch.log_softmax(logits_old, -1)
    return (log_old.exp() * (log_old - torch.log_softmax(logits, -1))).sum(-1)


def mlp(sizes: list[int], activation: str, out_gain: float) -> nn.Sequential:
    """Orthogonally initialised MLP; the last layer is scaled by ``out_gain``."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        lin = nn.Linear(a, b)
        last = i == len(sizes) - 2
        nn.init.orthogonal_(lin.weight, out_gain if last else np.sqrt(2))
        nn.init.zeros_(lin.bias)
        layers.append(lin)
        if not last:
            layers.append(make_activation(activation))
    return nn.Sequential(*layers)


def load_weights(module: nn.Module, weights: dict[str, np.ndarray]) -> None:
    """Load numpy ``weights`` into ``module``'s state; a missing or misshapen parameter is a ValueError naming it."""
    state = module.state_dict()
    for k, v in state.items():
        if k not in weights:
            raise ValueError(f"weights lack parameter '{k}'")
        if tuple(weights[k].shape) != tuple(v.shape):
            raise ValueError(f"parameter '{k}' has shape {tuple(weights[k].shape)}, expected {tuple(v.shape)}")
    module.load_state_dict({k: torch.tensor(np.asarray(weights[k])) for k in state})


class ActorCritic(nn.Module):
    """pi(a|s) and V(s) on normalised observations."""

    def __init__(self, obs_space: gym.Space, act_space: gym.Space, config: PolicyConfig = PolicyConfig()) -> None:
        super().__init__()
        if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
            raise ValueError(f"observation space must be a flat Box, got {obs_space}")
        self.config = config
        self.obs_dim = int(obs_space.shape[0])
        self.discrete = isinstance(act_space, gym.spaces.Discrete)
        if self.discrete:
            self.act_dim = int(act_space.n)
        elif isinstance(act_space, gym.spaces.Box) and len(act_space.shape) == 1:
            self.act_dim = int(act_space.shape[0])
        else:
            raise ValueError(f"action space must be Discrete or a flat Box, got {act_space}")
        hidden = list(config.hidden)
        self.actor = mlp([self.obs_dim, *hidden, self.act_dim], config.activation, 0.01)
        self.critic = mlp([self.obs_dim, *hidden, 1], config.activation, 1.0)
        if not self.discrete:
            self.log_std = nn.Parameter(torch.full((self.act_dim,), config.init_log_std),
                                        requires_grad=config.learn_log_std)
        self.obs_rms = RunningMeanStd((self.obs_dim,))
        self._norm_cache: tuple[float, torch.Tensor, torch.Tensor] | None = None

    @property
    def device(self) -> torch.device:
        """Where the networks are (``learner.device``; the CPU in rollout workers)."""
        return module_device(self)

    def normalize(self, obs: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Observations standardised by the running statistics and clipped, on the networks' device."""
        device = self.device
        x = torch.as_tensor(obs, dtype=torch.float32, device=device)
        if not self.config.normalize_obs:
            return x
        cache = self._norm_cache
        if cache is None or cache[0] != self.obs_rms.count or cache[1].device != device:
            mean = torch.as_tensor(self.obs_rms.mean, dtype=torch.float32, device=device)
            std = torch.as_tensor(np.sqrt(self.obs_rms.var + 1e-8), dtype=torch.float32, device=device)
            self._norm_cache = (self.obs_rms.count, mean, std)
        _, mean, std = self._norm_cache
        return torch.clamp((x - mean) / std, -self.config.obs_clip, self.config.obs_clip)

    def distribution(self, x: torch.Tensor) -> torch.distributions.Distribution:
        """pi(.|s) for normalised observations ``x``."""
        out = self.actor(x)
        if self.discrete:
            return Categorical(logits=out)
        return Normal(out, self.log_std.exp().expand_as(out))

    def log_prob(self, dist: torch.distributions.Distribution, actions: torch.Tensor) -> torch.Tensor:
        """log pi(a|s), summed over action dimensions for Gaussians."""
        lp = dist.log_prob(actions)
        return lp if self.discrete else lp.sum(-1)

    def entropy(self, dist: torch.distributions.Distribution) -> torch.Tensor:
        """Entropy of pi(.|s), summed over action dimensions for Gaussians."""
        ent = dist.entropy()
        return ent if self.discrete else ent.sum(-1)

    def log_prob_entropy(self, x: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """log pi(a|s) and the entropy of pi(.|s), each (N,), in closed form (the same values as
        :meth:`log_prob` and :meth:`entropy` of :meth:`distribution`, with fewer tensor operations: the PPO path)."""
        return self.log_prob_entropy_of(self.actor(x), actions)

    def log_prob_entropy_of(self, out: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`log_prob_entropy` from the actor's output ``out`` (logits, or the Gaussian's mean)."""
        if self.discrete:
            return categorical_log_prob_entropy(out, actions)
        return gaussian_log_prob(out, self.log_std, actions), gaussian_entropy(self.log_std).expand(len(out))

    def kl_from(self, old_out: torch.Tensor, old_log_std: torch.Tensor | None, out: torch.Tensor) -> torch.Tensor:
        """KL(pi_old(.|s) || pi(.|s)) per row, in closed form, from the actor's outputs before (``old_out``; a
        Gaussian's ``old_log_std``, None for logits) and now (``out``, with the current log-std)."""
        if self.discrete:
            return categorical_kl(old_out, out)
        return gaussian_kl(old_out, old_log_std, out, self.log_std)

    def value(self, x: torch.Tensor) -> torch.Tensor:
        """V(s) for normalised observations ``x``, shape (N,)."""
        return self.critic(x).squeeze(-1)

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Actions, log-probabilities and values for a batch of raw observations."""
        x = self.normalize(obs)
        dist = self.distribution(x)
        if deterministic:
            a = dist.probs.argmax(-1) if self.discrete else dist.mean
        else:
            a = dist.sample()
        return to_numpy(a), to_numpy(self.log_prob(dist, a)), to_numpy(self.value(x))

    @torch.no_grad()
    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """The actions of ``act(obs, deterministic=True)`` alone (no log-probabilities or values): the class of
        highest probability, computed as :class:`Categorical` normalises the logits, or the Gaussian's mean."""
        out = self.actor(self.normalize(obs))
        if self.discrete:
            out = torch.softmax(out - out.logsumexp(-1, keepdim=True), -1).argmax(-1)
        return to_numpy(out)

    def get_weights(self) -> dict[str, np.ndarray]:
        """Parameters and normaliser statistics as numpy arrays (one policy version)."""
        w = {k: v.detach().cpu().numpy().copy() for k, v in self.state_dict().items()}
        w.update({f"obs_rms.{k}": v for k, v in self.obs_rms.state().items()})
        return w

    def set_weights(self, weights: dict[str, np.ndarray]) -> None:
        """Load :meth:`get_weights` output; names a missing or misshapen parameter on error."""
        load_weights(self, weights)
        self.obs_rms.load({k: weights[f"obs_rms.{k}"] for k in ("mean", "var", "count")})
        self._norm_cache = None
