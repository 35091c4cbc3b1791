"""Shared numerics of the Quanser simulations: fixed-step integrators, the ZOH velocity filter, bounds.

Everything here is a pure function (or a small immutable object) over batches: a state batch has shape
``(B, n)``, an action batch ``(B, m)``. Facts: ``/work/shared/QUANSER_FACTS.md`` section 0
(``PhysicSystem`` semi-implicit Euler, ``VelocityFilter`` = ``cont2discrete`` ZOH of ``50 s / (s + 50)``).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

Derivative = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``f(s, u) -> ds/dt``: continuous-time right-hand side over a batch, shapes ``(B, n), (B, m) -> (B, n)``."""

Integrator = Literal["euler", "rk4"]
INTEGRATORS: tuple[str, ...] = ("euler", "rk4")


def semi_implicit_euler_step(f: Derivative, s: np.ndarray, u: np.ndarray, dt: float, n_q: int) -> np.ndarray:
    """One semi-implicit (symplectic) Euler step, as the originals' ``PhysicSystem``.

    The first ``n_q`` columns of ``s`` are positions q and the next ``n_q`` their velocities v; all
    derivatives come from the pre-step state: ``v' = v + dt * a``, then ``q' = q + dt * v'``. Any columns
    after ``2 * n_q`` (auxiliary states such as the ball balancer's plate angles) take a forward Euler step.
    """
    d = f(s, u)
    out = s + dt * d
    out[:, :n_q] = s[:, :n_q] + dt * out[:, n_q:2 * n_q]
    return out


def rk4_step(f: Derivative, s: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """One classical fourth-order Runge-Kutta step with the input held constant (zero-order hold)."""
    k1 = f(s, u)
    k2 = f(s + 0.5 * dt * k1, u)
    k3 = f(s + 0.5 * dt * k2, u)
    k4 = f(s + dt * k3, u)
    return s + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def integrate_step(f: Derivative, s: np.ndarray, u: np.ndarray, dt: float, *, n_q: int,
                   method: str) -> np.ndarray:
    """One fixed step of ``method`` (``"euler"`` = semi-implicit Euler, ``"rk4"``)."""
    if method == "euler":
        return semi_implicit_euler_step(f, s, u, dt, n_q)
    if method == "rk4":
        return rk4_step(f, s, u, dt)
    raise ValueError(f"integrator must be one of {list(INTEGRATORS)}, got {method!r}")


def check_integrator(method: str) -> str:
    """Return ``method`` if it names an integrator, else raise a ValueError listing the choices."""
    if method not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {list(INTEGRATORS)}, got {method!r}")
    return method


def check_timing(fs: float, fs_ctrl: float) -> int:
    """Number of simulation substeps per control step; fs_ctrl >= 50 Hz and fs = k * fs_ctrl as in the originals."""
    if fs_ctrl < 50:
        raise ValueError(f"fs_ctrl must be >= 50 Hz, got {fs_ctrl}")
    ratio = fs / fs_ctrl
    if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
        raise ValueError(f"fs must be an integer multiple of fs_ctrl, got fs={fs}, fs_ctrl={fs_ctrl}")
    return int(round(ratio))


def in_box(x: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Element-wise test ``|x_i| <= high_i`` for every column; ``(B, n) -> (B,)`` booleans.

    Replaces ``gym.spaces.Box.contains`` of the originals, which in gymnasium also checks dtypes.
    """
    return np.all(np.abs(x) <= high, axis=-1)


def as_batch(x: np.ndarray, width: int, name: str) -> np.ndarray:
    """``x`` as a float64 ``(B, width)`` array (a single row is promoted); raise naming ``name`` otherwise."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != width:
        raise ValueError(f"{name} must have shape (B, {width}) or ({width},), got {np.shape(x)}")
    return a


# ---------------------------------------------------------------------------------------------
# Velocity filter: continuous transfer function, discretised by zero-order hold.
# ---------------------------------------------------------------------------------------------

def expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small, well-scaled matrices)."""
    norm = float(np.abs(m).sum(axis=1).max()) if m.size else 0.0
    k = max(0, int(np.ceil(np.log2(norm / 0.25))) if norm > 0.25 else 0)
    a = m / (2.0 ** k)
    out = np.eye(m.shape[0])
    term = np.eye(m.shape[0])
    for i in range(1, 24):
        term = term @ a / i
        out = out + term
    for _ in range(k):
        out = out @ out
    return out


@dataclass(frozen=True)
class DiscreteFilter:
    """Discrete state-space filter ``z' = Ad z + Bd p``, ``v = C z + D p`` (one copy per channel)."""

    Ad: np.ndarray
    """(n, n) state matrix."""
    Bd: np.ndarray
    """(n,) input vector."""
    C: np.ndarray
    """(n,) output vector."""
    D: float
    """Feed-through."""

    @property
    def order(self) -> int:
        """Number of internal states per channel."""
        return int(self.Ad.shape[0])

    def rest_state(self, p: np.ndarray) -> np.ndarray:
        """Internal state at rest at the constant input ``p`` (``(..., ch) -> (..., ch, n)``)."""
        zss = np.linalg.solve(np.eye(self.order) - self.Ad, self.Bd)
        return np.asarray(p, dtype=np.float64)[..., None] * zss

    def output(self, z: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Filter output ``C z + D p`` for state ``(..., ch, n)`` and input ``(..., ch)``."""
        return z @ self.C + self.D * p

    def update(self, z: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Next internal state ``Ad z + Bd p``."""
        return z @ self.Ad.T + p[..., None] * self.Bd

    def state_from_output(self, v: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Invert :meth:`output` (first-order filters only): the state that outputs ``v`` at input ``p``."""
        if self.order != 1:
            raise ValueError(f"state_from_output needs a first-order filter, this one has order {self.order}")
        return ((np.asarray(v) - self.D * np.asarray(p)) / self.C[0])[..., None]


def zoh_filter(num: tuple[float, ...], den: tuple[float, ...], dt: float) -> DiscreteFilter:
    """Discretise the proper transfer function ``num(s)/den(s)`` by zero-order hold at step ``dt``.

    Controllable canonical realisation, then ``expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, 1]]``; the same
    discretisation as ``scipy.signal.cont2discrete(method='zoh')`` used by the originals' ``VelocityFilter``.
    """
    den_a = np.asarray(den, dtype=np.float64)
    if den_a.ndim != 1 or den_a.size < 2 or den_a[0] == 0:
        raise ValueError(f"den must list >= 2 coefficients with a non-zero leading one, got {den}")
    n = den_a.size - 1
    num_a = np.asarray(num, dtype=np.float64)
    if num_a.ndim != 1 or num_a.size > n + 1:
        raise ValueError(f"num must have at most {n + 1} coefficients (proper filter), got {num}")
    a = den_a / den_a[0]
    b = np.concatenate([np.zeros(n + 1 - num_a.size), num_a]) / den_a[0]
    d = b[0]
    c = b[1:] - d * a[1:]                       # strictly proper remainder, highest power first
    A = np.zeros((n, n))
    A[:-1, 1:] = np.eye(n - 1)
    A[-1, :] = -a[1:][::-1]
    Bc = np.zeros(n)
    Bc[-1] = 1.0
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n] = A * dt
    aug[:n, n] = Bc * dt
    e = expm(aug)
    return DiscreteFilter(Ad=e[:n, :n], Bd=e[:n, n].copy(), C=c[::-1].copy(), D=float(d))


def first_order_velocity_filter(dt: float, omega: float = 50.0) -> DiscreteFilter:
    """The originals' default velocity filter ``omega s / (s + omega)`` (omega = 50 rad/s) at step ``dt``."""
    return zoh_filter((omega, 0.0), (1.0, omega), dt)
