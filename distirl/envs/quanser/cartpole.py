"""Quanser linear cart-pole swing-up, as the original ``CartpoleSwingShort-v0`` / ``CartpoleSwingLong-v0``.

Facts: ``/work/shared/QUANSER_FACTS.md`` section 3 (copy A, ``cartpole/base.py``, ``cartpole.py`` and
``common.py``). 500 Hz simulation and control (2 ms), 2000 steps (short pole, as copy A) or 10000 (long).

- State ``(x, th, x_dot, th_dot)``: cart position, pole angle (0 hanging, +-pi upright; kept unwrapped),
  rates. Observation ``(x, sin th, cos th, x_dot, th_dot)`` (sin before cos), bounds +-(0.407, 1, 1, inf, inf).
- Action: motor voltage, declared +-24 V but, as in the original, applied unclipped; each simulation
  step adds ``1e-6 N(0, 1)`` V of noise.
- Reward ``1 - cos th`` in [0, 2] from the pre-step state (maximum return 4000 short / 20000 long).
- Terminated when the pre-step cart position has ``|x| > 0.407 - 0.1``; that step then runs with zero
  voltage (as the original). There is no angle termination in the swing-up task.
- Reset: ``x = 0``, rates 0, ``th = 0.01 U(-pi, pi)`` from the env's seeded RNG; one env step with
  action 0 runs and its observation is returned.
- Velocities: the original differentiates positions backwards, which equals the semi-implicit Euler
  velocities up to rounding; the integrator velocities are used directly.

Deliberate deviations from the original:
- gymnasium 1.x API; ``options={"state": s}`` replaces the sampled initial state; bad actions raise.
- The action noise comes from the env's seeded RNG (the original used the global ``np.random``), so the
  same seed gives the same episode; ``action_noise=0`` turns it off. :meth:`CartpoleSwingEnv.dynamics`
  is the noise-free model.
- Observations are float32 (the original returned float64 arrays against a float32 box).
- ``info["state"]`` keeps th unwrapped (the original wrapped the returned th to [-pi, pi)); the
  stabilisation ids (CartpoleStab*) are not implemented.
- ``integrator="rk4"`` is offered besides the original semi-implicit Euler (the default).
- Kept on purpose: copy A's sign of the centripetal term in the cart equation (``- mp pl sin th th_dot^2``);
  the Lagrangian of this mass matrix has ``+`` (copy B). ``CartpoleParams.centripetal_sign = +1`` gives the
  energy-conserving model (used by the energy test).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import gymnasium as gym
import numpy as np

from distirl.envs.quanser.base import QuanserEnv
from distirl.envs.quanser.common import as_batch, check_timing, integrate_step

X_LIM = 0.814 / 2.0
"""Half of the track length [m]."""
SAFE_RANGE = 0.1
"""Safety margin before the track end [m]; |x| > X_LIM - SAFE_RANGE terminates."""
ACT_MAX = 24.0
"""Declared voltage bound [V] (not enforced by the simulation)."""
OBS_MAX = np.array([X_LIM, 1.0, 1.0, np.inf, np.inf])
"""Observation box half-widths."""


@dataclass(frozen=True)
class CartpoleParams:
    """Physical parameters of the cart-pole [A cartpole/base.py:114-143]; defaults are the short pole."""

    g: float = 9.81
    """Gravity [m/s^2]."""
    eta_m: float = 1.0
    """Motor efficiency."""
    eta_g: float = 1.0
    """Planetary gearbox efficiency."""
    Kg: float = 3.71
    """Planetary gearbox ratio."""
    Jm: float = 3.9e-7
    """Rotor inertia [kg m^2]."""
    r_mp: float = 6.35e-3
    """Motor pinion radius [m]."""
    Rm: float = 2.6
    """Armature resistance [Ohm]."""
    Kt: float = 0.00767
    """Motor torque constant [N m/A]."""
    Km: float = 0.00767
    """Back-EMF constant [V s/rad]."""
    mc: float = 0.37
    """Cart mass [kg]."""
    mp: float = 0.127
    """Pole mass [kg] (long pole: 0.23)."""
    pl: float = 0.3365 / 2.0
    """Half of the pole length [m] (long pole: 0.641 / 2)."""
    Beq: float = 5.4
    """Equivalent viscous damping of the cart."""
    Bp: float = 0.0024
    """Viscous damping at the pole."""
    centripetal_sign: float = -1.0
    """Sign of ``mp pl sin th th_dot^2`` in the cart equation: -1 as copy A, +1 as the Lagrangian (copy B)."""

    @classmethod
    def for_pole(cls, long_pole: bool) -> CartpoleParams:
        """Parameters of the short (0.3365 m, 0.127 kg) or long (0.641 m, 0.23 kg) pole."""
        return replace(cls(), mp=0.23, pl=0.641 / 2.0) if long_pole else cls()

    @property
    def Jp(self) -> float:
        """Pole inertia about its centre of mass, mp pl^2 / 3 [kg m^2]."""
        return self.mp * self.pl ** 2 / 3.0

    @property
    def Jeq(self) -> float:
        """Equivalent cart mass mc + eta_g Kg^2 Jm / r_mp^2 [kg]."""
        return self.mc + self.eta_g * self.Kg ** 2 * self.Jm / self.r_mp ** 2


def cartpole_force(x_dot: np.ndarray, v: np.ndarray, p: CartpoleParams) -> np.ndarray:
    """Motor force on the cart, ``(eta_g Kg eta_m Kt) / (Rm r_mp) (eta_m V - Kg Km x_dot / r_mp)`` [N]."""
    return (p.eta_g * p.Kg * p.eta_m * p.Kt) / (p.Rm * p.r_mp) * (p.eta_m * v - p.Kg * p.Km * x_dot / p.r_mp)


def cartpole_derivative(s: np.ndarray, u: np.ndarray, p: CartpoleParams) -> np.ndarray:
    """``ds/dt`` solving ``M(th) (x_dd, th_dd) = f`` [A cartpole/base.py:145-160].

    ``M = [[mp + Jeq, mp pl cos th], [mp pl cos th, Jp + mp pl^2]]``,
    ``f = (F - Beq x_dot + sign mp pl sin th th_dot^2, -Bp th_dot - mp pl g sin th)``.
    """
    th, xd, thd = s[:, 1], s[:, 2], s[:, 3]
    st, ct = np.sin(th), np.cos(th)
    m11 = p.mp + p.Jeq
    m12 = p.mp * p.pl * ct
    m22 = p.Jp + p.mp * p.pl ** 2
    f0 = cartpole_force(xd, u[:, 0], p) - p.Beq * xd + p.centripetal_sign * p.mp * p.pl * st * thd ** 2
    f1 = -p.Bp * thd - p.mp * p.pl * p.g * st
    det = m11 * m22 - m12 * m12
    return np.stack([xd, thd, (m22 * f0 - m12 * f1) / det, (m11 * f1 - m12 * f0) / det], axis=1)


def cartpole_energy(s: np.ndarray, p: CartpoleParams) -> np.ndarray:
    """``E = 1/2 q_dot^T M(th) q_dot - mp g pl cos th``, ``(B, 4) -> (B,)``.

    Lagrangian of the cart (equivalent mass Jeq) and the pole (centre of mass at ``(x + pl sin th,
    -pl cos th)``, inertia Jp): ``T = 1/2 (mp + Jeq) x_dot^2 + mp pl cos th x_dot th_dot
    + 1/2 (Jp + mp pl^2) th_dot^2``, ``V = -mp g pl cos th``. Conserved for ``centripetal_sign = +1``.
    """
    th, xd, thd = s[:, 1], s[:, 2], s[:, 3]
    kin = (0.5 * (p.mp + p.Jeq) * xd ** 2 + p.mp * p.pl * np.cos(th) * xd * thd
           + 0.5 * (p.Jp + p.mp * p.pl ** 2) * thd ** 2)
    return kin - p.mp * p.g * p.pl * np.cos(th)


def cartpole_momentum(s: np.ndarray, p: CartpoleParams) -> np.ndarray:
    """Generalised momentum of the cyclic coordinate x, ``dL/dx_dot = (mp + Jeq) x_dot + mp pl cos th th_dot``."""
    return (p.mp + p.Jeq) * s[:, 2] + p.mp * p.pl * np.cos(s[:, 1]) * s[:, 3]


def cartpole_ctrl_step(s: np.ndarray, a: np.ndarray, p: CartpoleParams, *, dt: float, n_sub: int,
                       method: str = "euler", noise: np.ndarray | None = None) -> np.ndarray:
    """One control step: ``n_sub`` substeps at voltage ``a``, plus ``noise[i]`` at substep i (``(n_sub, B, 1)``)."""
    for i in range(n_sub):
        u = a if noise is None else a + noise[i]
        s = integrate_step(lambda x, v: cartpole_derivative(x, v, p), s, u, dt, n_q=2, method=method)
    return s


def cartpole_state_to_obs(s: np.ndarray) -> np.ndarray:
    """``(x, th, x_dot, th_dot) -> (x, sin th, cos th, x_dot, th_dot)``."""
    return np.stack([s[:, 0], np.sin(s[:, 1]), np.cos(s[:, 1]), s[:, 2], s[:, 3]], axis=1)


class CartpoleSwingEnv(QuanserEnv):
    """Cart-pole swing-up (see the module docstring); batch physics for MPC via :meth:`dynamics`."""

    state_dim = 4

    def __init__(self, *, long_pole: bool = False, fs: float = 500.0, fs_ctrl: float = 500.0,
                 params: CartpoleParams | None = None, integrator: str = "euler", action_noise: float = 1e-6,
                 render_mode: str | None = None) -> None:
        super().__init__(fs=fs, fs_ctrl=fs_ctrl, n_sub=check_timing(fs, fs_ctrl), integrator=integrator,
                         render_mode=render_mode)
        if action_noise < 0:
            raise ValueError(f"action_noise must be >= 0, got {action_noise}")
        self.long_pole = bool(long_pole)
        """Long (0.641 m) instead of short (0.3365 m) pole."""
        self.params = params if params is not None else CartpoleParams.for_pole(self.long_pole)
        """Physical parameters."""
        self.action_noise = float(action_noise)
        """Standard deviation of the Gaussian voltage noise per simulation step [V]."""
        high = OBS_MAX.astype(np.float32)
        self.observation_space = gym.spaces.Box(low=-high, high=high, dtype=np.float32)
        self.action_space = gym.spaces.Box(low=-ACT_MAX, high=ACT_MAX, shape=(1,), dtype=np.float32)
        self.reward_range = (0.0, 2.0)

    # ----- batch interface ---------------------------------------------------------------------
    def dynamics(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Next state batch after one control step of the noise-free model."""
        s = as_batch(state, 4, "state")
        a = as_batch(action, 1, "action")
        return cartpole_ctrl_step(s, a, self.params, dt=self.dt, n_sub=self.n_sub, method=self.integrator)

    def state_to_obs(self, state: np.ndarray) -> np.ndarray:
        """Observation batch of a state batch."""
        return cartpole_state_to_obs(as_batch(state, 4, "state"))

    def obs_to_state(self, obs: np.ndarray) -> np.ndarray:
        """State batch of an observation batch, ``th`` wrapped to (-pi, pi] (the dynamics are 2 pi-periodic)."""
        o = as_batch(obs, 5, "obs")
        return np.stack([o[:, 0], np.arctan2(o[:, 1], o[:, 2]), o[:, 3], o[:, 4]], axis=1)

    def reward_batch(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> np.ndarray:
        """The step reward ``1 - cos th`` of the pre-step observation (``action``, ``next_obs`` unused)."""
        o = as_batch(obs, 5, "obs")
        as_batch(action, 1, "action")
        as_batch(next_obs, 5, "next_obs")
        return 1.0 - o[:, 2]

    # ----- gymnasium API -----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        s0 = self._initial_state_option(options, 4)
        if s0 is None:
            s0 = np.array([0.0, 0.01 * self.np_random.uniform(-np.pi, np.pi), 0.0, 0.0])
        self._state = s0
        obs, _, _, _, info = self.step(np.zeros(1))
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        a = self._check_action(action)
        s = self._state[None, :]
        reward = float(1.0 - np.cos(s[0, 1]))
        terminated = bool(abs(s[0, 0]) > X_LIM - SAFE_RANGE)
        if terminated:
            a = 0.0 * a
        noise = self.action_noise * self.np_random.standard_normal((self.n_sub, 1, 1))
        self._state = cartpole_ctrl_step(s, a, self.params, dt=self.dt, n_sub=self.n_sub,
                                         method=self.integrator, noise=noise)[0]
        obs = cartpole_state_to_obs(self._state[None, :])[0].astype(np.float32)
        return obs, reward, terminated, False, {"state": self.state, "applied_action": (a + noise[-1])[0]}
