"""A learned terminal value for MPC: ``V(s) ~ sum_k gamma^k r_{t+k}`` under the controller's own behaviour, added
at the end of each planned sequence (POLO, Lowrey et al. 2019; TD-MPC, Hansen et al. 2022) so a short horizon
still sees what happens after it.

The rewards are the planner's: the task's reward of each decision-step transition ``(s_t, a_t, s_{t+1})``, so
``-sum_t gamma^t r_t - gamma^H V(s_H)`` is one consistent discounted objective. Targets are discounted returns
of the controller's episodes, bootstrapped with the current ``V`` where an episode was cut by its time limit,
refitted ``rounds`` times.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn


@dataclass(frozen=True)
class ValueConfig:
    """Network and training schedule of the terminal value (``hidden: 0`` turns it off)."""

    hidden: int = 0
    """Units per hidden layer; 0: no terminal value."""
    layers: int = 2
    """Hidden layers."""
    lr: float = 1e-3
    """Adam learning rate."""
    batch_size: int = 128
    """Minibatch size."""
    epochs: int = 50
    """Passes over the controller's transitions per round."""
    rounds: int = 3
    """Target refits (each recomputes the bootstrapped targets with the latest ``V``)."""

    def __post_init__(self) -> None:
        if self.hidden < 0:
            raise ValueError(f"model.value.hidden must be >= 0, got {self.hidden}")
        for name in ("layers", "batch_size", "epochs", "rounds"):
            if getattr(self, name) < 1:
                raise ValueError(f"model.value.{name} must be >= 1, got {getattr(self, name)}")
        if self.lr <= 0:
            raise ValueError(f"model.value.lr must be > 0, got {self.lr}")


def discounted_returns(rewards: np.ndarray, gamma: float, bootstrap: float = 0.0) -> np.ndarray:
    """``G_t = r_t + gamma G_{t+1}`` over one episode's rewards ``(T,)``, with ``G_T = bootstrap``."""
    g = np.empty(len(rewards), np.float64)
    running = float(bootstrap)
    for t in range(len(rewards) - 1, -1, -1):
        running = float(rewards[t]) + gamma * running
        g[t] = running
    return g


class TerminalValue:
    """``V(s)``: an MLP on normalised observations with a normalised scalar output; numpy or torch in."""

    def __init__(self, *, state_dim: int, config: ValueConfig, seed: int = 0) -> None:
        if config.hidden < 1:
            raise ValueError("TerminalValue needs model.value.hidden >= 1")
        self.config, self.state_dim = config, state_dim
        gen = torch.Generator().manual_seed(seed + 7919)
        sizes = [state_dim] + [config.hidden] * config.layers + [1]
        mods: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            lin = nn.Linear(a, b)
            with torch.no_grad():
                bound = 1.0 / a ** 0.5
                lin.weight.uniform_(-bound, bound, generator=gen)
                lin.bias.uniform_(-bound, bound, generator=gen)
            mods += [lin] + ([nn.Tanh()] if i < len(sizes) - 2 else [])
        self.net = nn.Sequential(*mods)
        self.rng = np.random.default_rng(seed + 7919)
        self.stats = {"s_mean": np.zeros(state_dim, np.float32), "s_std": np.ones(state_dim, np.float32),
                      "v_mean": np.zeros(1, np.float32), "v_std": np.ones(1, np.float32)}
        self.trained = False

    @torch.no_grad()
    def value_torch(self, s: torch.Tensor) -> torch.Tensor:
        """``V`` of a batch of observations ``(N, D)`` as ``(N,)`` float32."""
        st = {k: torch.from_numpy(v) for k, v in self.stats.items()}
        return self.net((s.float() - st["s_mean"]) / st["s_std"])[:, 0] * st["v_std"] + st["v_mean"]

    def __call__(self, s: np.ndarray) -> np.ndarray:
        """``V`` of observations ``(N, D)``."""
        return self.value_torch(torch.as_tensor(np.asarray(s, np.float32))).numpy()

    def fit(self, episodes: list[tuple[np.ndarray, np.ndarray, bool]], gamma: float) -> float:
        """Fit on ``(observations (T + 1, D), rewards (T,), terminated)`` episodes; returns the last round's MSE
        (in reward units) against its targets."""
        eps = [(np.asarray(o, np.float32), np.asarray(r, np.float64), bool(d)) for o, r, d in episodes if len(r)]
        if not eps:
            raise ValueError("TerminalValue.fit: no transitions")
        s = np.concatenate([o[:-1] for o, _, _ in eps])
        mean, std = s.mean(axis=0), np.maximum(s.std(axis=0), 1e-6)
        self.stats["s_mean"], self.stats["s_std"] = mean.astype(np.float32), std.astype(np.float32)
        opt = torch.optim.Adam(self.net.parameters(), lr=self.config.lr)
        mse = 0.0
        for _ in range(self.config.rounds):
            targets = np.concatenate([
                discounted_returns(r, gamma, 0.0 if done or not self.trained else float(self(o[-1:])[0]))
                for o, r, done in eps])
            mse = self._regress(s, targets, opt)
            self.trained = True
        return mse

    def _regress(self, s: np.ndarray, g: np.ndarray, opt: torch.optim.Optimizer) -> float:
        v_mean, v_std = float(g.mean()), max(float(g.std()), 1e-6)
        old_mean, old_std = float(self.stats["v_mean"][0]), float(self.stats["v_std"][0])
        last = self.net[-1]
        if self.trained:
            with torch.no_grad():           # keep V's current outputs while the output scale changes
                last.weight.mul_(old_std / v_std)
                last.bias.mul_(old_std / v_std).add_((old_mean - v_mean) / v_std)
        self.stats["v_mean"], self.stats["v_std"] = np.float32([v_mean]), np.float32([v_std])
        x = torch.from_numpy((s - self.stats["s_mean"]) / self.stats["s_std"]).float()
        y = torch.from_numpy((g - v_mean) / v_std).float()
        n, bs = len(x), self.config.batch_size
        for _ in range(self.config.epochs):
            order = torch.from_numpy(self.rng.permutation(n))
            for lo in range(0, n, bs):
                idx = order[lo:lo + bs]
                loss = ((self.net(x[idx])[:, 0] - y[idx]) ** 2).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
        with torch.no_grad():
            return float((((self.net(x)[:, 0] - y) * v_std) ** 2).mean())

    def get_weights(self) -> dict[str, np.ndarray]:
        """Parameters and normalisers as numpy arrays, keys prefixed ``value.``."""
        w = {f"value.net.{k}": v.detach().numpy().copy() for k, v in self.net.state_dict().items()}
        w.update({f"value.{k}": v.copy() for k, v in self.stats.items()})
        return w

    def set_weights(self, weights: dict[str, np.ndarray]) -> None:
        """Adopt :meth:`get_weights` (the ``value.`` keys of a model's weights)."""
        self.net.load_state_dict({k[len("value.net."):]: torch.tensor(v) for k, v in weights.items()
                                  if k.startswith("value.net.")})
        for k in self.stats:
            self.stats[k] = np.asarray(weights[f"value.{k}"], np.float32).reshape(self.stats[k].shape)
        self.trained = True

    def weight_shapes(self) -> dict[str, tuple[int, ...]]:
        """Expected shapes of :meth:`get_weights` (for loading files)."""
        return {k: tuple(v.shape) for k, v in self.get_weights().items()}
