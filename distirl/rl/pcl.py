"""Path Consistency Learning (Nachum, Norouzi, Xu, Schuurmans 2017, "Bridging the gap between value and policy based
reinforcement learning"): a policy pi_theta and a value V_phi trained together to satisfy the soft consistency of
the entropy-regularised objective O_ENT = O_ER + tau H along sub-trajectories of sampled paths.

The soft-optimal value and policy are V*(s) = tau log sum_a exp(Q*(s, a) / tau) and
pi*(a|s) = exp((Q*(s, a) - V*(s)) / tau); with deterministic dynamics they satisfy, along every path,

    C(s_{i:i+d}) = -V(s_i) + gamma^d V(s_{i+d}) + sum_{j<d} gamma^j (r_{i+j} - tau log pi(a_{i+j} | s_{i+j})) = 0,

and PCL minimises O_PCL = sum over sub-trajectories of C^2 / 2 in theta and phi, on the newest paths and on replayed
ones (the consistency holds for any behaviour policy, so replayed paths are as valid as on-policy ones). Its gradients
are those of the paper's updates (eq. 14):

    -dO/dtheta = tau C sum_{j<d} gamma^j grad log pi_theta(a_{i+j} | s_{i+j}),
    -dO/dphi   = C (grad V_phi(s_i) - gamma^d grad V_phi(s_{i+d})).

Episode ends. A sub-trajectory stops early at the end of its episode or of its fragment: after a terminal state
V = 0 (no bootstrap term), after a time-limit truncation or at the fragment's last step it bootstraps from
V(s') of the true next observation, with the discount gamma^k of the k < d steps it holds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import torch
from torch import nn

from distirl.nets.optim import adam

PATH_FIELDS = ("obs", "next_obs", "actions", "rewards", "terminated", "truncated")
"""The time-major arrays of a batch of paths: (T, N, obs_dim), (T, N, obs_dim), (T, N), (T, N), (T, N), (T, N)."""


@dataclass(frozen=True)
class PCLConfig:
    """Hyper-parameters of PCL (names after the paper: tau, the rollout d, gamma, eta_pi, eta_v)."""

    tau: float = 0.05
    """Entropy temperature tau of O_ENT = O_ER + tau H."""
    rollout_length: int = 20
    """d: steps of each sub-trajectory s_{i:i+d} (shorter where an episode or fragment ends first)."""
    gamma: float = 0.99
    """Discount factor."""
    pi_lr: float = 7e-4
    """Adam step size eta_pi of the policy."""
    v_lr: float = 7e-4
    """Adam step size eta_v of the value network."""
    replay_capacity: int = 4096
    """Replayed paths kept (one path: one env's T steps of a fragment); the oldest are overwritten."""
    replay_share: float = 0.5
    """Share of replayed paths in each gradient step's batch (the rest are the version's new paths); 0: on-policy."""
    gradient_steps: int = 1
    """Gradient steps per policy version, each on the new paths and a fresh replay sample."""
    max_grad_norm: float = 0.0
    """Global gradient-norm clip of each step (policy and value together); 0 disables."""

    def __post_init__(self) -> None:
        for key in ("tau", "pi_lr", "v_lr"):
            value = getattr(self, key)
            if not value > 0 or not math.isfinite(value):
                raise ValueError(f"pcl.{key} must be a finite number > 0, got {value}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"pcl.gamma must be in (0, 1], got {self.gamma}")
        if self.rollout_length < 1:
            raise ValueError(f"pcl.rollout_length must be >= 1, got {self.rollout_length}")
        if self.replay_capacity < 1 or self.gradient_steps < 1:
            raise ValueError(f"pcl.replay_capacity ({self.replay_capacity}) and pcl.gradient_steps "
                             f"({self.gradient_steps}) must be >= 1")
        if not 0.0 <= self.replay_share < 1.0:
            raise ValueError(f"pcl.replay_share must be in [0, 1), got {self.replay_share}")
        if not self.max_grad_norm >= 0:
            raise ValueError(f"pcl.max_grad_norm must be >= 0 (0 disables), got {self.max_grad_norm}")


def _shift(x: torch.Tensor, j: int) -> torch.Tensor:
    """``x[t + j]`` at row t of a time-major tensor, zero past its end."""
    if j == 0:
        return x
    return torch.cat([x[j:], torch.zeros_like(x[:j])])


def path_consistency(V: torch.Tensor, V_next: torch.Tensor, r: torch.Tensor, log_pi: torch.Tensor,
                     terminated: torch.Tensor, truncated: torch.Tensor, *, gamma: float, tau: float,
                     d: int) -> torch.Tensor:
    """C(s_{i:i+d}) for every start i of time-major (T, N) paths: -V(s_i) + gamma^k V_end + sum_{j<k} gamma^j
    (r_{i+j} - tau log pi(a_{i+j}|s_{i+j})).

    ``V`` is V(s_t), ``V_next`` V(s'_t) of the step's true next observation; k = d, or fewer where the episode or the
    path ends first; V_end = 0 when the last step terminated, else ``V_next`` of it (inside an episode s'_t = s_{t+1},
    so that is V(s_{i+d})). Returns (T, N).
    """
    T = V.shape[0]
    u = r - tau * log_pi
    ended = terminated | truncated
    live = torch.ones_like(V, dtype=torch.bool)       # the sub-trajectory from i still runs at step i + j
    C = -V
    discount = 1.0
    for j in range(min(d, T)):
        live = live & (torch.arange(T, device=V.device) + j < T)[:, None]
        C = C + torch.where(live, discount * _shift(u, j), torch.zeros_like(u))
        stop = live & (_shift(ended, j) | (j == d - 1))           # its last step (the path's own end: below)
        stop = stop | (live & (torch.arange(T, device=V.device) + j == T - 1)[:, None])
        boot = torch.where(_shift(terminated, j), torch.zeros_like(V_next), _shift(V_next, j))
        C = C + torch.where(stop, discount * gamma * boot, torch.zeros_like(boot))
        live = live & ~stop
        discount *= gamma
    return C


def pcl_objective(C: torch.Tensor) -> torch.Tensor:
    """O_PCL = mean over sub-trajectories of C^2 / 2 (the paper's sum, divided by their number)."""
    return 0.5 * (C ** 2).mean()


class PathModel(Protocol):
    """What PCL needs of its networks (an :class:`~distirl.nets.policy.ActorCritic` is one): the value network's
    parameters are those named ``critic*``, the policy's all others."""

    def normalize(self, obs: torch.Tensor) -> torch.Tensor: ...
    def distribution(self, x: torch.Tensor) -> torch.distributions.Distribution: ...
    def log_prob(self, dist: torch.distributions.Distribution, actions: torch.Tensor) -> torch.Tensor: ...
    def value(self, x: torch.Tensor) -> torch.Tensor: ...
    def named_parameters(self) -> Any: ...


class PCL:
    """The PCL update on batches of paths (:data:`PATH_FIELDS`, tensors); ``update(paths) -> metrics``.

    One Adam optimiser with two parameter groups, policy at ``pi_lr`` and value at ``v_lr``, so that one optimiser
    state travels in checkpoints."""

    def __init__(self, model: PathModel, config: PCLConfig = PCLConfig()) -> None:
        self.model, self.config = model, config
        named = list(model.named_parameters())
        self.pi_params = [p for n, p in named if not n.startswith("critic") and p.requires_grad]
        self.v_params = [p for n, p in named if n.startswith("critic")]
        self.optimizer = adam([{"params": self.pi_params, "lr": config.pi_lr},
                               {"params": self.v_params, "lr": config.v_lr}], eps=1e-5)

    def consistency(self, paths: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """(C (T, N), mean entropy of pi over the paths' states) under the current networks."""
        m, c = self.model, self.config
        T, N = paths["rewards"].shape
        obs, next_obs = paths["obs"], paths["next_obs"]
        x = m.normalize(obs.reshape(T * N, -1))
        dist = m.distribution(x)
        log_pi = m.log_prob(dist, paths["actions"].reshape(T * N, *paths["actions"].shape[2:])).reshape(T, N)
        V = m.value(x).reshape(T, N)
        V_next = m.value(m.normalize(next_obs.reshape(T * N, -1))).reshape(T, N)
        C = path_consistency(V, V_next, paths["rewards"], log_pi, paths["terminated"], paths["truncated"],
                             gamma=c.gamma, tau=c.tau, d=c.rollout_length)
        return C, dist.entropy().mean()

    def update(self, paths: dict[str, torch.Tensor]) -> dict[str, float]:
        """One Adam step of theta and phi down O_PCL on ``paths``."""
        C, entropy = self.consistency(paths)
        loss = pcl_objective(C)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        cap = self.config.max_grad_norm if self.config.max_grad_norm > 0 else float("inf")
        grad_norm = nn.utils.clip_grad_norm_(self.pi_params + self.v_params, cap)
        self.optimizer.step()
        return {"pcl_loss": float(loss.detach()), "consistency_abs": float(C.detach().abs().mean()),
                "entropy": float(entropy.detach()), "grad_norm": float(grad_norm)}

    def state(self) -> dict[str, Any]:
        """The optimiser's state (the networks travel separately)."""
        return {"optimizer": self.optimizer.state_dict()}

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state`."""
        self.optimizer.load_state_dict(state["optimizer"])
