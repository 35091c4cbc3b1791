"""Maximum (causal) entropy IRL with known dynamics: log-space soft value iteration (backward pass),
expected state visitation frequencies (forward pass) and the exact gradient.

References: Ziebart, Maas, Bagnell & Dey (2008) 'Maximum Entropy Inverse Reinforcement Learning',
Algorithm 1; Ziebart (2010, thesis) ch. 6 for the causal (soft Bellman) form used here:
``Q_t(s, a) = r(s) + sum_s' P(s'|s, a) V_{t+1}(s')``, ``V_t(s) = log sum_a exp Q_t(s, a)``.
Working with V = log Z instead of Z keeps long horizons free of overflow.
The objective maximised is the MaxEnt dual ``L(theta) = theta . f_tilde - sum_s p0(s) V_0(s)``,
whose gradient is exactly ``f_tilde - sum_s D_s phi(s)`` (expert minus expected feature counts).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from distirl.envs.tabular_mdp import MDPError, TabularMDP
from distirl.irl.problem import IRLProblem
from distirl.irl.result import IRLResult
from distirl.irl.tabular_demos import feature_counts


def logsumexp(x: np.ndarray, axis: int) -> np.ndarray:
    """``log sum exp x`` along ``axis``, shifted by the maximum for stability."""
    m = np.max(x, axis=axis, keepdims=True)
    return np.squeeze(m, axis=axis) + np.log(np.sum(np.exp(x - m), axis=axis))


def _action_major(mdp: TabularMDP) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """``P`` as CSR (A * S, S) with row ``a * S + s``, and its transpose (built once per MDP).

    Action-major rows make the reductions over actions contiguous, which is what makes them fast.
    """
    if "P_am" not in mdp._cache:
        S, A = mdp.n_states, mdp.n_actions
        P_am = sp.csr_matrix(mdp.P.transpose(1, 0, 2).reshape(A * S, S))
        mdp._cache["P_am"] = (P_am, P_am.T.tocsr())
    return mdp._cache["P_am"]


def soft_value_iteration_finite(mdp: TabularMDP, r: np.ndarray, T: int) -> tuple[np.ndarray, np.ndarray]:
    """Backward pass over T steps: returns (pi_t(a|s) (T, S, A), V_0 (S,)); undiscounted, V_T = 0.

    ``V_t = m + log sum_a exp(Q_t - m)`` with ``m = max_a Q_t``, so nothing overflows; the local
    action probabilities ``pi_t = exp(Q_t - V_t)`` (Ziebart's ``Z_a / Z_s``) come from the same exponentials.
    """
    S, A = mdp.n_states, mdp.n_actions
    P_am, _ = _action_major(mdp)
    pi = np.empty((T, A, S))
    V = np.zeros(S)
    r = np.asarray(r, dtype=np.float64)
    for t in range(T - 1, -1, -1):
        Q = (P_am @ V).reshape(A, S)
        Q += r
        m = Q.max(axis=0)
        e = pi[t]
        np.subtract(Q, m, out=e)
        np.exp(e, out=e)
        z = e.sum(axis=0)
        e /= z
        V = m + np.log(z)
    return pi.transpose(0, 2, 1), V


def expected_svf_finite(mdp: TabularMDP, pi: np.ndarray) -> np.ndarray:
    """Forward pass: ``D_s = sum_{t<T} D_{s,t}`` with ``D_{.,0} = p0`` (Ziebart 2008, Alg. 1); pi (T, S, A)."""
    _, PT_am = _action_major(mdp)
    D = mdp.p0.copy()
    total = D.copy()
    for t in range(pi.shape[0] - 1):
        D = PT_am @ (pi[t].T * D).ravel()
        total += D
    return total


def soft_value_iteration_discounted(mdp: TabularMDP, r: np.ndarray, *, tol: float = 1e-12,
                                    max_iter: int = 100_000) -> tuple[np.ndarray, np.ndarray]:
    """Infinite-horizon soft values ``V = log sum_a exp(r + gamma P V)``: (pi (S, A), V (S,))."""
    S, A = mdp.n_states, mdp.n_actions
    P = mdp.P_sparse()
    V = np.zeros(S)
    for _ in range(max_iter):
        Q = r[:, None] + mdp.discount * (P @ V).reshape(S, A)
        V_new = logsumexp(Q, axis=1)
        done = np.max(np.abs(V_new - V)) < tol
        V = V_new
        if done:
            break
    Q = r[:, None] + mdp.discount * (P @ V).reshape(S, A)
    return np.exp(Q - V[:, None]), V


def expected_svf_discounted(mdp: TabularMDP, pi: np.ndarray) -> np.ndarray:
    """Discounted visitation ``D = p0 + gamma P_pi^T D``, solved exactly (sparse LU)."""
    S, A = mdp.n_states, mdp.n_actions
    weights = sp.diags(pi.ravel()) @ mdp.P_sparse()
    summer = sp.kron(sp.eye(S), np.ones((1, A)), format="csr")
    P_pi = (summer @ weights).tocsc()
    M = sp.eye(S, format="csc") - mdp.discount * P_pi.T
    return spla.spsolve(M.tocsc(), mdp.p0)


def maxent_pass(mdp: TabularMDP, r: np.ndarray, *, variant: str = "finite",
                T: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One backward + forward pass: (expected SVF D (S,), V_0 (S,), soft policy pi)."""
    if variant == "finite":
        pi, V = soft_value_iteration_finite(mdp, r, mdp.horizon if T is None else T)
        return expected_svf_finite(mdp, pi), V, pi
    if variant == "discounted":
        pi, V = soft_value_iteration_discounted(mdp, r)
        return expected_svf_discounted(mdp, pi), V, pi
    raise MDPError(f"MaxEnt variant must be 'finite' or 'discounted', got {variant!r}")


def maxent_objective_and_svf(mdp: TabularMDP, r: np.ndarray, svf_expert: np.ndarray, *,
                             variant: str = "finite", T: int | None = None) -> tuple[float, np.ndarray]:
    """Dual objective ``sum_s svf_E(s) r(s) - p0 . V_0`` and its gradient in r, ``svf_E - D``."""
    D, V, _ = maxent_pass(mdp, r, variant=variant, T=T)
    return float(svf_expert @ r - mdp.p0 @ V), svf_expert - D


def maxent_gradient(mdp: TabularMDP, theta: np.ndarray, f_expert: np.ndarray, *,
                    variant: str = "finite", features: np.ndarray | None = None,
                    T: int | None = None) -> tuple[float, np.ndarray]:
    """Objective ``theta . f_tilde - p0 . V_0`` and exact gradient ``f_tilde - D^T phi`` in theta."""
    phi = mdp.features if features is None else features
    r = phi @ theta
    D, V, _ = maxent_pass(mdp, r, variant=variant, T=T)
    return float(theta @ f_expert - mdp.p0 @ V), f_expert - D @ phi


@dataclass(frozen=True)
class AdamConfig:
    """Adam step (Kingma & Ba 2015) used for gradient ascent on IRL objectives."""

    lr: float = 0.1
    """Step size alpha."""
    beta1: float = 0.9
    """First-moment decay."""
    beta2: float = 0.999
    """Second-moment decay."""
    eps: float = 1e-8
    """Denominator offset."""


class AdamAscent:
    """Plain-numpy Adam for maximisation."""

    def __init__(self, cfg: AdamConfig, shape: tuple[int, ...]) -> None:
        self.cfg = cfg
        self.m = np.zeros(shape)
        self.v = np.zeros(shape)
        self.t = 0

    def step(self, x: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Return ``x`` moved along ascent direction ``g``."""
        c = self.cfg
        self.t += 1
        self.m = c.beta1 * self.m + (1 - c.beta1) * g
        self.v = c.beta2 * self.v + (1 - c.beta2) * g * g
        m_hat = self.m / (1 - c.beta1 ** self.t)
        v_hat = self.v / (1 - c.beta2 ** self.t)
        return x + c.lr * m_hat / (np.sqrt(v_hat) + c.eps)


class GradientAscent:
    """Plain gradient ascent ``x + lr * g``."""

    def __init__(self, lr: float) -> None:
        self.lr = lr

    def step(self, x: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Return ``x + lr * g``."""
        return x + self.lr * g


def make_ascent(name: str, lr: float, shape: tuple[int, ...]) -> GradientAscent | AdamAscent:
    """Optimizer by name: 'gd' or 'adam'."""
    if name == "gd":
        return GradientAscent(lr)
    if name == "adam":
        return AdamAscent(AdamConfig(lr=lr), shape)
    raise MDPError(f"optimizer must be 'gd' or 'adam', got {name!r}")


@dataclass(frozen=True)
class MaxEntConfig:
    """MaxEnt IRL with a linear reward ``r = phi @ theta``."""

    variant: Literal["finite", "discounted"] = "finite"
    """'finite': horizon-T undiscounted pass; 'discounted': infinite horizon with the MDP's gamma."""
    iterations: int = 200
    """Gradient steps."""
    lr: float = 0.1
    """Step size."""
    optimizer: Literal["gd", "adam"] = "gd"
    """'gd': plain gradient ascent; 'adam': Adam."""
    l2: float = 0.0
    """L2 penalty on theta (subtracted from the objective as l2/2 ||theta||^2)."""
    log_every: int = 10
    """Record objective and gradient norm every this many iterations."""

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise MDPError(f"maxent.iterations must be >= 1, got {self.iterations}")
        if self.lr <= 0:
            raise MDPError(f"maxent.lr must be > 0, got {self.lr}")


def maxent_expert_counts(mdp: TabularMDP, states: np.ndarray, variant: str) -> np.ndarray:
    """Expert feature counts ``f_tilde``: undiscounted ('finite') or discounted ('discounted')."""
    gamma = 1.0 if variant == "finite" else mdp.discount
    return feature_counts(mdp.features, states, gamma)


class MaxEntIRL:
    """Linear-reward MaxEnt IRL by gradient ascent on the dual (Ziebart et al. 2008)."""

    config_cls: ClassVar[type] = MaxEntConfig
    requires: ClassVar[frozenset[str]] = frozenset({"demos"})

    def __init__(self, cfg: MaxEntConfig) -> None:
        self.cfg = cfg

    def fit(self, problem: IRLProblem) -> IRLResult:
        """Learn theta from the demonstrations; their length T should equal the MDP horizon (finite)."""
        problem.require(self.requires, "MaxEnt IRL")
        mdp, cfg, states = problem.mdp, self.cfg, problem.demos.states
        f_E = maxent_expert_counts(mdp, states, cfg.variant)
        theta = np.zeros(mdp.n_features)
        opt = make_ascent(cfg.optimizer, cfg.lr, theta.shape)
        history = []
        for it in range(cfg.iterations):
            obj, g = maxent_gradient(mdp, theta, f_E, variant=cfg.variant, T=states.shape[1])
            obj -= 0.5 * cfg.l2 * float(theta @ theta)
            g = g - cfg.l2 * theta
            if it % cfg.log_every == 0 or it == cfg.iterations - 1:
                history.append({"iteration": it, "objective": obj, "grad_norm": float(np.linalg.norm(g))})
            theta = opt.step(theta, g)
        return IRLResult(reward=mdp.features @ theta, weights=theta, history=tuple(history))
