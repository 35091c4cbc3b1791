"""Deep MaxEnt IRL (Wulfmeier, Ondruska & Posner 2016): an MLP reward r_psi(phi(s)) trained by
back-propagating the MaxEnt gradient dL/dr(s) = D_E(s) - E[D(s)] (expert minus expected SVF)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
import torch
from torch import nn

from distirl.envs.tabular_mdp import MDPError
from distirl.irl.maxent import maxent_objective_and_svf
from distirl.irl.problem import IRLProblem
from distirl.irl.result import IRLResult
from distirl.irl.tabular_demos import empirical_svf
from distirl.nets.activations import activation as make_activation
from distirl.nets.optim import adam


@dataclass(frozen=True)
class DeepMaxEntConfig:
    """Deep MaxEnt IRL settings."""

    hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the reward MLP."""
    activation: Literal["relu", "tanh"] = "relu"
    """Hidden activation."""
    variant: Literal["finite", "discounted"] = "finite"
    """MaxEnt pass, as in :class:`distirl.irl.maxent.MaxEntConfig`."""
    iterations: int = 200
    """Gradient steps."""
    lr: float = 1e-2
    """Adam step size."""
    weight_decay: float = 1e-3
    """L2 on the MLP weights (Adam weight decay)."""
    reward_l2: float = 1.0
    """L2 penalty on the reward values, subtracted from the objective as reward_l2/2 ||r||^2."""
    seed: int = 0
    """Torch seed of the initial weights."""
    log_every: int = 10
    """Record metrics every this many iterations."""
    threads: int = 1
    """torch intra-op threads while fitting (restored afterwards); a small MLP gains nothing from more."""

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise MDPError(f"deep_maxent.iterations must be >= 1, got {self.iterations}")
        if self.threads < 1:
            raise MDPError(f"deep_maxent.threads must be >= 1, got {self.threads}")
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise MDPError(f"deep_maxent.hidden must list positive widths, got {self.hidden}")


def reward_mlp(n_in: int, hidden: tuple[int, ...], activation: str) -> nn.Module:
    """MLP from features to a scalar reward."""
    layers: list[nn.Module] = []
    width = n_in
    for h in hidden:
        layers += [nn.Linear(width, h), make_activation(activation)]
        width = h
    layers.append(nn.Linear(width, 1))
    return nn.Sequential(*layers)


def init_reward_net(n_features: int, cfg: DeepMaxEntConfig) -> nn.Module:
    """The reward MLP with its seeded initial weights, in float64."""
    torch.manual_seed(cfg.seed)
    return reward_mlp(n_features, cfg.hidden, cfg.activation).double()


def train_reward_net(net: nn.Module, problem: IRLProblem, cfg: DeepMaxEntConfig) -> tuple[dict, ...]:
    """Adam ascent of the MaxEnt objective through ``net``, in place; returns the logged metrics."""
    mdp, states = problem.mdp, problem.demos.states
    phi = torch.as_tensor(mdp.features, dtype=torch.float64)
    gamma = 1.0 if cfg.variant == "finite" else mdp.discount
    svf_E = empirical_svf(mdp.n_states, states, gamma)
    opt = adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    history = []
    for it in range(cfg.iterations):
        r = net(phi).squeeze(-1)
        obj, grad_r = maxent_objective_and_svf(mdp, r.detach().numpy(), svf_E, variant=cfg.variant, T=states.shape[1])
        r_np = r.detach().numpy()
        obj -= 0.5 * cfg.reward_l2 * float(r_np @ r_np)
        grad_r = grad_r - cfg.reward_l2 * r_np
        opt.zero_grad()
        # ascent on L: minimise -L, whose gradient in r is -(svf_E - D - reward_l2 r)
        r.backward(-torch.as_tensor(grad_r))
        opt.step()
        if it % cfg.log_every == 0 or it == cfg.iterations - 1:
            history.append({"iteration": it, "objective": obj, "grad_norm": float(np.linalg.norm(grad_r))})
    return tuple(history)


class DeepMaxEntIRL:
    """MaxEnt IRL with a neural reward over state features."""

    config_cls: ClassVar[type] = DeepMaxEntConfig
    requires: ClassVar[frozenset[str]] = frozenset({"demos"})

    def __init__(self, cfg: DeepMaxEntConfig) -> None:
        self.cfg = cfg

    def fit(self, problem: IRLProblem) -> IRLResult:
        """Train a freshly seeded reward MLP on the demonstrations; the reward is its output per state."""
        problem.require(self.requires, "deep MaxEnt IRL")
        threads = torch.get_num_threads()
        torch.set_num_threads(self.cfg.threads)
        try:
            net = init_reward_net(problem.mdp.n_features, self.cfg)
            history = train_reward_net(net, problem, self.cfg)
            with torch.no_grad():
                reward = net(torch.as_tensor(problem.mdp.features, dtype=torch.float64)).squeeze(-1).numpy().copy()
        finally:
            torch.set_num_threads(threads)
        return IRLResult(reward=reward, weights=None, history=history, info={"net": net})
