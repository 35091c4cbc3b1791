"""Deep MaxEnt IRL (Wulfmeier, Ondruska & Posner 2016): an MLP reward r_psi(phi(s)) trained by
back-propagating the MaxEnt gradient dL/dr(s) = D_E(s) - E[D(s)] (expert minus expected SVF)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from torch import nn

from distirl.envs.tabular_mdp import MDPError, TabularMDP, validate_trajectories
from distirl.irl.demos import empirical_svf
from distirl.irl.maxent import IRLResult, maxent_objective_and_svf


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

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise MDPError(f"deep_maxent.iterations must be >= 1, got {self.iterations}")
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise MDPError(f"deep_maxent.hidden must list positive widths, got {self.hidden}")


def reward_mlp(n_in: int, hidden: tuple[int, ...], activation: str) -> nn.Module:
    """MLP from features to a scalar reward."""
    act = {"relu": nn.ReLU, "tanh": nn.Tanh}[activation]
    layers: list[nn.Module] = []
    width = n_in
    for h in hidden:
        layers += [nn.Linear(width, h), act()]
        width = h
    layers.append(nn.Linear(width, 1))
    return nn.Sequential(*layers)


class DeepMaxEntIRL:
    """MaxEnt IRL with a neural reward over state features."""

    def __init__(self, mdp: TabularMDP, cfg: DeepMaxEntConfig) -> None:
        self.mdp = mdp
        self.cfg = cfg
        torch.manual_seed(cfg.seed)
        self.net = reward_mlp(mdp.n_features, cfg.hidden, cfg.activation).double()
        self.phi = torch.as_tensor(mdp.features, dtype=torch.float64)

    def reward(self) -> np.ndarray:
        """Current reward over states (S,)."""
        with torch.no_grad():
            return self.net(self.phi).squeeze(-1).numpy().copy()

    def fit(self, states: np.ndarray) -> IRLResult:
        """Train the reward MLP on demonstration states (M, T)."""
        cfg = self.cfg
        states, _ = validate_trajectories(self.mdp, states)
        gamma = 1.0 if cfg.variant == "finite" else self.mdp.discount
        svf_E = empirical_svf(self.mdp.n_states, states, gamma)
        opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        history = []
        for it in range(cfg.iterations):
            r = self.net(self.phi).squeeze(-1)
            obj, grad_r = maxent_objective_and_svf(self.mdp, r.detach().numpy(), svf_E,
                                                   variant=cfg.variant, T=states.shape[1])
            r_np = r.detach().numpy()
            obj -= 0.5 * cfg.reward_l2 * float(r_np @ r_np)
            grad_r = grad_r - cfg.reward_l2 * r_np
            opt.zero_grad()
            # ascent on L: minimise -L, whose gradient in r is -(svf_E - D - reward_l2 r)
            r.backward(-torch.as_tensor(grad_r))
            opt.step()
            if it % cfg.log_every == 0 or it == cfg.iterations - 1:
                history.append({"iteration": it, "objective": obj, "grad_norm": float(np.linalg.norm(grad_r))})
        return IRLResult(reward=self.reward(), weights=None, history=tuple(history))
