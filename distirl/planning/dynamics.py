"""Learned dynamics: an (ensemble of) MLP(s) on normalised (state, action) predicting the normalised state change.

Nagabandi et al. 2018 ("Neural Network Dynamics for Model-Based Deep RL with Model-Free Fine-Tuning", Eqn. 1):
``s_{t+1} = s_t + f_theta(s_t, a_t)``, trained by minibatch MSE on normalised targets
``(s_{t+1} - s_t - mu_delta) / sigma_delta``. With ``ensemble > 1`` (PETS, Chua et al. 2018) K members are
trained on bootstrap resamples; the prediction is their mean and their spread is available to the cost.

With ``history = h > 0`` the model also sees the last h observations and actions: its state is
``z_t = (o_t, o_{t-1}, ..., o_{t-h}, a_{t-1}, ..., a_{t-h})`` (:func:`stack_history`), for observations that are
not Markov (filtered velocities, hidden plate angles); it predicts the change of ``o_t`` and shifts the rest.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from distirl.hardware import native_bfloat16
from distirl.nets.optim import adam
from distirl.planning.inference import PREDICT_DTYPES, InferenceMLP, warn_once


@dataclass(frozen=True)
class DynamicsConfig:
    """Network, optimiser and training schedule of the dynamics model."""

    hidden: int = 500
    """Units per hidden layer (the seed: 500-512)."""
    layers: int = 2
    """Hidden layers."""
    ensemble: int = 1
    """Ensemble members K (1: a single model)."""
    lr: float = 1e-3
    """Adam learning rate (the seed: 1e-3)."""
    batch_size: int = 512
    """Minibatch size (the seed: 512)."""
    epochs: int = 30
    """Passes over the aggregated data per training call."""
    weight_decay: float = 0.0
    """Adam weight decay."""
    predict_dtype: str = "float32"
    """Number type of predictions (planning and the error figures): ``float32``, or ``bfloat16`` (a bfloat16 copy
    of the network, on CPUs with native bfloat16 (AVX-512 BF16 or AMX); elsewhere, where it would be emulated and
    far slower, float32 is used and the log says so; the state update ``s + delta`` stays float32). Training is
    always float32. Where a path fails its probe on this CPU, prediction falls back to one that passes
    (:mod:`distirl.planning.inference`; ``predict_path`` says which)."""
    history: int = 0
    """Past observations and actions in the model's input (0: ``(o_t, a_t)`` only)."""

    def __post_init__(self) -> None:
        for name in ("hidden", "layers", "ensemble", "batch_size", "epochs"):
            if getattr(self, name) < 1:
                raise ValueError(f"model.{name} must be >= 1, got {getattr(self, name)}")
        if self.history < 0:
            raise ValueError(f"model.history must be >= 0, got {self.history}")
        if self.lr <= 0:
            raise ValueError(f"model.lr must be > 0, got {self.lr}")
        if self.predict_dtype not in PREDICT_DTYPES:
            raise ValueError(f"model.predict_dtype must be one of {sorted(PREDICT_DTYPES)}, got {self.predict_dtype!r}")


@dataclass(frozen=True)
class Normaliser:
    """Per-dimension mean and std (std floored at 1e-6)."""

    mean: np.ndarray
    """(D,) mean."""
    std: np.ndarray
    """(D,) standard deviation."""

    @classmethod
    def fit(cls, x: np.ndarray) -> Normaliser:
        """Statistics of the rows of ``x`` (N, D)."""
        return cls(mean=x.mean(axis=0), std=np.maximum(x.std(axis=0), 1e-6))


def stack_history(obs: np.ndarray, actions: np.ndarray, history: int) -> np.ndarray:
    """Model states ``z_t = (o_t, o_{t-1}, ..., o_{t-h}, a_{t-1}, ..., a_{t-h})`` of one episode, ``(T_o, D (h + 1)
    + A h)`` from observations ``(T_o, D)`` and the actions taken so far ``(T_a, A)``, ``T_o - 1 <= T_a <= T_o``
    (an action after the last observation is not used). Before the start ``o_{-j} = o_0`` and ``a_{-j} = 0``."""
    obs, actions = np.asarray(obs, np.float32), np.asarray(actions, np.float32)
    t_o, h = obs.shape[0], history
    if not t_o - 1 <= actions.shape[0] <= t_o:
        raise ValueError(f"stack_history: {t_o} observations need {t_o - 1} or {t_o} actions, got {actions.shape[0]}")
    if h == 0:
        return obs
    o = np.concatenate([np.repeat(obs[:1], h, axis=0), obs])                      # o[h + t] = o_t
    a = np.concatenate([np.zeros((h, actions.shape[1]), np.float32), actions[:t_o - 1]])  # a[h + t] = a_t
    cols = [o[h - j:h - j + t_o] for j in range(h + 1)] + [a[h - j:h - j + t_o] for j in range(1, h + 1)]
    return np.concatenate(cols, axis=1)


def shift_history(z: torch.Tensor, o_next: torch.Tensor, a: torch.Tensor, obs_dim: int, history: int) -> torch.Tensor:
    """``z_{t+1}`` from ``z_t`` ``(N, D (h + 1) + A h)``, the next observation ``(N, D)`` and the action ``(N, A)``."""
    if history == 0:
        return o_next
    d, past_obs_end = obs_dim, obs_dim * (history + 1)
    return torch.cat([o_next, z[:, :d * history], a, z[:, past_obs_end:z.shape[1] - a.shape[1]]], dim=1)


class EnsembleMLP(nn.Module):
    """K independent MLPs evaluated together with batched matrix products: ``(K, N, in) -> (K, N, out)``."""

    def __init__(self, *, k: int, n_in: int, n_out: int, hidden: int, layers: int) -> None:
        super().__init__()
        sizes = [n_in] + [hidden] * layers + [n_out]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for a, b in zip(sizes[:-1], sizes[1:]):
            w = torch.empty(k, a, b)
            for i in range(k):
                nn.init.kaiming_uniform_(w[i].T, a=5 ** 0.5)   # nn.Linear's default initialisation
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(torch.zeros(k, 1, b)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n = len(self.weights)
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(b, x, w)
            if i < n - 1:
                x = torch.relu(x)
        return x


def prediction_dtype(name: str) -> torch.dtype:
    """The number type predictions use for ``model.predict_dtype``: bfloat16 only where the CPU has it natively
    (emulated bfloat16 scored 41x fewer candidates per second than float32 on an AVX2-only AMD EPYC), float32
    otherwise, said once in the log."""
    dtype = PREDICT_DTYPES[name]
    if dtype == torch.bfloat16 and not native_bfloat16():
        warn_once("model.predict_dtype=bfloat16: this CPU has no native bfloat16 (no avx512_bf16 or amx_bf16), "
                  "where it is emulated and far slower; predicting in float32")
        return torch.float32
    return dtype


class DynamicsModel:
    """``o' = o + delta``, ``delta`` from K MLPs on normalised ``(z, a)``; numpy in, numpy out (float32).

    ``state_dim`` is the observation's D; the model state ``z`` (:func:`stack_history`) has ``z_dim`` columns,
    the observation first (``z = o`` without history)."""

    def __init__(self, *, state_dim: int, action_dim: int, config: DynamicsConfig, seed: int = 0) -> None:
        torch.manual_seed(seed)
        self.config = config
        self.state_dim, self.action_dim = state_dim, action_dim
        self.z_dim = state_dim * (config.history + 1) + action_dim * config.history
        self.net = EnsembleMLP(k=config.ensemble, n_in=self.z_dim + action_dim, n_out=state_dim,
                               hidden=config.hidden, layers=config.layers)
        self.rng = np.random.default_rng(seed)
        self.in_norm: Normaliser | None = None
        self.out_norm: Normaliser | None = None
        self.version = 0
        self._stats: dict[str, torch.Tensor] = {}
        self._predict_net: InferenceMLP | None = None     # the network in predict_dtype, made on first use

    # ----- training -----------------------------------------------------------------------------
    def train(self, s: np.ndarray, a: np.ndarray, s_next: np.ndarray, epochs: int | None = None) -> float:
        """Refit the normalisers and train for ``epochs`` (default ``config.epochs``) by minibatch MSE
        on the normalised change of the observation; ``s`` holds model states ``(N, z_dim)``, ``s_next`` the next
        observations (or next model states: their first D columns). Returns the last epoch's mean training loss."""
        s, a, s_next = (np.asarray(v, np.float32) for v in (s, a, s_next))
        if not (s.shape[0] == a.shape[0] == s_next.shape[0]):
            raise ValueError(f"train: states {s.shape}, actions {a.shape}, next states {s_next.shape} differ in N")
        if s.shape[1] != self.z_dim:
            raise ValueError(f"train: states have {s.shape[1]} columns, the model state has {self.z_dim} "
                             f"(observation {self.state_dim}, history {self.config.history})")
        x = np.concatenate([s, a], axis=1)
        d = s_next[:, :self.state_dim] - s[:, :self.state_dim]
        self.in_norm, self.out_norm = Normaliser.fit(x), Normaliser.fit(d)
        self._cache_stats()
        xt = torch.from_numpy((x - self.in_norm.mean) / self.in_norm.std).float()
        yt = torch.from_numpy((d - self.out_norm.mean) / self.out_norm.std).float()
        cfg, k, n = self.config, self.config.ensemble, x.shape[0]
        opt = adam(self.net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        # each member sees its own bootstrap resample (a plain permutation for a single model)
        boot = [np.arange(n)] if k == 1 else [self.rng.integers(0, n, n) for _ in range(k)]
        loss_sum = 0.0
        for _ in range(cfg.epochs if epochs is None else epochs):
            perms = np.stack([b[self.rng.permutation(n)] for b in boot])    # (K, N)
            loss_sum, batches = 0.0, 0
            for lo in range(0, n, cfg.batch_size):
                idx = torch.from_numpy(perms[:, lo:lo + cfg.batch_size])
                loss = ((self.net(xt[idx]) - yt[idx]) ** 2).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
                loss_sum += float(loss.detach())
                batches += 1
            loss_sum /= max(batches, 1)
        self.version += 1
        self._predict_net = None
        return loss_sum

    def _cache_stats(self) -> None:
        self._stats = {name: torch.tensor(np.asarray(v, np.float32))
                       for name, v in (("in_mean", self.in_norm.mean), ("in_std", self.in_norm.std),
                                       ("out_mean", self.out_norm.mean), ("out_std", self.out_norm.std))}

    # ----- prediction ---------------------------------------------------------------------------
    def _inference_net(self) -> InferenceMLP:
        if self._predict_net is None:
            self._predict_net = InferenceMLP(self.net, prediction_dtype(self.config.predict_dtype))
        return self._predict_net

    @property
    def predict_path(self) -> str:
        """How predictions run on this CPU: ``fused-float32``, ``module-float32``, ``fused-bf16`` or
        ``module-bf16`` (:class:`~distirl.planning.inference.InferenceMLP`)."""
        return self._inference_net().path

    @torch.no_grad()
    def step_torch(self, s: torch.Tensor, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Next model state ``(N, z_dim)`` (the mean over members) and the ensemble std of the next
        observation ``(N, D)`` (zeros for K = 1), from model states ``(N, z_dim)``."""
        if self.in_norm is None:
            raise RuntimeError("the dynamics model has not been trained yet")
        st, k = self._stats, self.config.ensemble
        x = (torch.cat([s, a], dim=1) - st["in_mean"]) / st["in_std"]
        d = self._inference_net()(x).float() * st["out_std"] + st["out_mean"]                  # (K, N, D)
        o = s[:, :self.state_dim]
        if k == 1:
            o_next, spread = o + d[0], torch.zeros_like(o)
        else:
            o_next, spread = o + d.mean(dim=0), d.std(dim=0, unbiased=False)
        return shift_history(s, o_next, a, self.state_dim, self.config.history), spread

    def predict(self, s: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Next model states ``(N, z_dim)`` of model state and action batches (observations without history)."""
        out, _ = self.step_torch(torch.as_tensor(np.asarray(s, np.float32)), torch.as_tensor(np.asarray(a, np.float32)))
        return out.numpy()

    def rollout(self, s0: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Open-loop prediction: observations ``(P, H + 1, D)`` from model state ``s0`` (z_dim,) or (P, z_dim)
        under ``actions`` (P, H, A), and the ensemble spread per step ``(P, H)`` (mean over dimensions)."""
        p, h, _ = actions.shape
        s = torch.as_tensor(np.broadcast_to(np.asarray(s0, np.float32), (p, self.z_dim)).copy())
        a = torch.as_tensor(np.asarray(actions, np.float32))
        out = [s[:, :self.state_dim]]
        spread = torch.zeros(p, h)
        for t in range(h):
            s, sd = self.step_torch(s, a[:, t])
            spread[:, t] = sd.mean(dim=1)
            out.append(s[:, :self.state_dim])
        return torch.stack(out, dim=1).numpy(), spread.numpy()

    # ----- weights ------------------------------------------------------------------------------
    def get_weights(self) -> dict[str, np.ndarray]:
        """Network parameters and normaliser statistics as numpy arrays (for planner actors)."""
        w = {k: v.detach().numpy().copy() for k, v in self.net.state_dict().items()}
        for name, norm in (("in", self.in_norm), ("out", self.out_norm)):
            if norm is not None:
                w[f"{name}_mean"], w[f"{name}_std"] = norm.mean, norm.std
        return w

    def set_weights(self, weights: dict[str, np.ndarray], version: int) -> None:
        """Adopt weights from :meth:`get_weights` as ``version``."""
        net = {k: torch.tensor(v) for k, v in weights.items() if k.startswith(("weights", "biases"))}  # copies
        self.net.load_state_dict(net)
        self.in_norm = Normaliser(weights["in_mean"], weights["in_std"])
        self.out_norm = Normaliser(weights["out_mean"], weights["out_std"])
        self._cache_stats()
        self._predict_net = None
        self.version = version

    def save(self, path: str | Path) -> None:
        """Write the trained weights and normalisers to an ``.npz`` file (no pickle)."""
        if self.in_norm is None:
            raise RuntimeError("the dynamics model has not been trained yet")
        np.savez(path, version=np.int64(self.version), **self.get_weights())

    def load(self, path: str | Path) -> None:
        """Adopt the weights :meth:`save` wrote; a ValueError names the file and the missing or misshapen key."""
        want = {k: tuple(v.shape) for k, v in self.net.state_dict().items()}
        d_in, d_out = self.z_dim + self.action_dim, self.state_dim
        want.update({"in_mean": (d_in,), "in_std": (d_in,), "out_mean": (d_out,), "out_std": (d_out,), "version": ()})
        try:
            with np.load(path, allow_pickle=False) as z:
                got = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise ValueError(f"{path}: not a readable dynamics model file ({exc})") from None
        for key, shape in want.items():
            if key not in got:
                raise ValueError(f"{path}: no {key!r} (a file written by DynamicsModel.save has {sorted(want)})")
            if got[key].shape != shape:
                c = self.config
                raise ValueError(f"{path}: {key!r} has shape {got[key].shape}, this model (hidden {c.hidden}, layers "
                                 f"{c.layers}, ensemble {c.ensemble}, history {c.history}) expects {shape}")
        self.set_weights({k: v.astype(np.float32) for k, v in got.items() if k != "version"}, int(got["version"]))


def prediction_errors(model: DynamicsModel, episodes: list[tuple[np.ndarray, np.ndarray]], horizon: int
                      ) -> dict[str, float]:
    """One-step and ``horizon``-step open-loop mean squared error of predicted states on held-out episodes.

    ``episodes`` holds ``(states (T + 1, D), actions (T, A))``. The H-step error averages, over every start
    t with ``t + H <= T``, the squared error of the state predicted H steps ahead from the true ``s_t``.
    Also returns both errors divided by the per-dimension variance of the states (``*_nmse``).
    """
    one, multi, states = [], [], []
    d = model.state_dim
    for s, a in episodes:
        t_len = a.shape[0]
        states.append(s)
        z = stack_history(s, a, model.config.history)
        one.append((model.predict(z[:-1], a)[:, :d] - s[1:]) ** 2)
        if t_len >= horizon:
            starts = np.arange(t_len - horizon + 1)
            acts = np.stack([a[t:t + horizon] for t in starts])
            pred, _ = model.rollout(z[starts], acts) if len(starts) else (None, None)
            multi.append((pred[:, -1] - s[starts + horizon]) ** 2)
    var = np.maximum(np.concatenate(states).var(axis=0), 1e-12)
    one_e = np.concatenate(one)
    out = {"one_step_mse": float(one_e.mean()), "one_step_nmse": float((one_e / var).mean())}
    if multi:
        m = np.concatenate(multi)
        out.update({f"h{horizon}_mse": float(m.mean()), f"h{horizon}_nmse": float((m / var).mean())})
    return out


class EnvModel:
    """The environment's own batch physics behind the :class:`DynamicsModel` prediction interface: a reference
    that separates optimiser quality from model error.

    From observations (``obs -> state -> dynamics^repeat -> obs``; ``obs_to_state`` guesses what the observation
    hides), or with ``full_state`` from model states ``z = (obs, exact simulator state)`` (the planner's ceiling
    with a perfect model; the environment must then be wrapped to observe ``z``)."""

    def __init__(self, env, action_repeat: int = 1, full_state: bool = False) -> None:
        self.base = env.unwrapped
        self.repeat, self.full_state = action_repeat, full_state
        self.state_dim = int(self.base.observation_space.shape[0])
        self.z_dim = self.state_dim + (self.base.state_dim if full_state else 0)
        self.action_dim = int(env.action_space.shape[0])
        self.version = 0
        self.config = DynamicsConfig(ensemble=1)
        self.predict_path = "simulator"

    def step_torch(self, s: torch.Tensor, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Next model state batch of the true dynamics and zero spread."""
        z = s.numpy().astype(np.float64)
        x = z[:, self.state_dim:] if self.full_state else self.base.obs_to_state(z)
        u = a.numpy().astype(np.float64)
        for _ in range(self.repeat):
            x = self.base.dynamics(x, u)
        nxt = self.base.state_to_obs(x)
        if self.full_state:
            nxt = np.concatenate([nxt, x], axis=1)
        nxt = torch.from_numpy(nxt.astype(np.float32))
        return nxt, torch.zeros(len(nxt), self.state_dim)

    def train(self, *args, **kwargs) -> float:
        """Nothing to learn."""
        return 0.0

    def predict(self, s: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Next model states ``(N, z_dim)``."""
        s_t, a_t = torch.as_tensor(np.asarray(s, np.float32)), torch.as_tensor(np.asarray(a, np.float32))
        return self.step_torch(s_t, a_t)[0].numpy()
