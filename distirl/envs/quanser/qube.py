"""Quanser Qube (rotary/Furuta pendulum) swing-up, as the original ``Qube-100-v0``.

Facts: ``/work/shared/QUANSER_FACTS.md`` section 1 (copy A, TU Darmstadt ``quanser_robots``,
``qube/base.py`` and ``qube/qube.py``). 200 Hz simulation, 100 Hz control (2 substeps), 600 steps (6 s).

- State ``s = (th, al, th_dot, al_dot)``: arm angle, pendulum angle (0 hanging, +-pi upright), rates.
- Observation ``(cos th, sin th, cos al, sin al, th_dot, al_dot)``, float32, bounds +-(1, 1, 1, 1, 30, 40).
- Action: arm motor voltage, +-5 V. A virtual joint-limit spring (the "action limiter") replaces the
  command before every substep when the arm passes +-1.5 rad moving outwards.
- Reward from the pre-step state and the raw action:
  ``r = exp(-(al_m^2 + 5e-3 al_dot^2 + 0.1 th^2 + 2e-2 th_dot^2 + 3e-3 a^2)) * dt_ctrl`` with
  ``al_m = (al mod 2 pi) - pi``; the maximum return is 6.
- Terminated when the pre-step state is outside the state box +-(2, 4 pi, 30, 40) (so, as in the
  original, one step late; the step still runs).
- Reset: ``0.01 N(0, I)`` from the env's seeded RNG, one zero-voltage substep without the limiter,
  then one env step with action 0 whose observation is returned.

Deliberate deviations from the original:
- gymnasium 1.x API: ``reset(seed=, options=) -> (obs, info)``, 5-tuple ``step``; ``options={"state": s}``
  replaces the sampled initial state (the calibration steps still run).
- The simulation runs in float64 (the original kept its state in float32); observations are float32.
- A bad action raises ValueError (the original asserted); ``info`` holds ``state`` and ``applied_action``
  (the original's ``s`` and ``a``). The ``Parameterized`` wrapper becomes the ``params=QubeParams(...)`` argument.
- Not implemented: copy B's variant (50 Hz control, filtered velocities) and the real-robot ids.
- ``integrator="rk4"`` is offered besides the original semi-implicit Euler (the default).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from distirl.envs.quanser.base import QuanserEnv
from distirl.envs.quanser.common import as_batch, check_timing, in_box, integrate_step

STATE_MAX = np.array([2.0, 4.0 * np.pi, 30.0, 40.0])
"""State box half-widths (th, al, th_dot, al_dot) [A qube/base.py:17-18]."""
OBS_MAX = np.array([1.0, 1.0, 1.0, 1.0, 30.0, 40.0])
"""Observation box half-widths."""
ACT_MAX = 5.0
"""Voltage bound [V]."""
TH_LIM_MIN = 1.5
"""Arm angle where the virtual joint-limit spring starts [rad] (safety_th_lim)."""


@dataclass(frozen=True)
class QubeParams:
    """Physical parameters of the Qube [A qube/base.py:142-172]."""

    g: float = 9.81
    """Gravity [m/s^2]."""
    Rm: float = 8.4
    """Motor resistance [Ohm]."""
    km: float = 0.042
    """Back-EMF constant [V s/rad], also the torque constant."""
    Mr: float = 0.095
    """Rotary arm mass [kg]."""
    Lr: float = 0.085
    """Rotary arm length [m]."""
    Dr: float = 5e-6
    """Arm viscous damping [N m s/rad]."""
    Mp: float = 0.024
    """Pendulum mass [kg]."""
    Lp: float = 0.129
    """Pendulum length [m]."""
    Dp: float = 1e-6
    """Pendulum viscous damping [N m s/rad]."""

    @property
    def c(self) -> tuple[float, float, float, float, float]:
        """Constants c0..c4 of the equations of motion (Jr, Jp about the links' centres of mass)."""
        Jr = self.Mr * self.Lr ** 2 / 12.0
        Jp = self.Mp * self.Lp ** 2 / 12.0
        c1 = 0.25 * self.Mp * self.Lp ** 2
        return (Jr + self.Mp * self.Lr ** 2, c1, 0.5 * self.Mp * self.Lp * self.Lr, Jp + c1,
                0.5 * self.Mp * self.Lp * self.g)


def qube_derivative(s: np.ndarray, u: np.ndarray, p: QubeParams) -> np.ndarray:
    """``ds/dt`` of the Furuta pendulum, ``M(al) (th_dd, al_dd) = f`` [A qube/base.py:185-208].

    ``M = [[c0 + c1 sin^2 al, c2 cos al], [c2 cos al, c3]]``, torque ``km (V - km th_dot) / Rm``,
    ``f = (tau - Dr th_dot - c1 sin(2 al) th_dot al_dot + c2 sin al al_dot^2,
    -Dp al_dot + 0.5 c1 sin(2 al) th_dot^2 - c4 sin al)``.
    """
    c0, c1, c2, c3, c4 = p.c
    al, thd, ald = s[:, 1], s[:, 2], s[:, 3]
    sa, ca, s2a = np.sin(al), np.cos(al), np.sin(2.0 * al)
    m11 = c0 + c1 * sa * sa
    m12 = c2 * ca
    det = m11 * c3 - m12 * m12
    trq = p.km * (u[:, 0] - p.km * thd) / p.Rm
    f0 = trq - p.Dr * thd - (c1 * s2a * thd * ald - c2 * sa * ald * ald)
    f1 = -p.Dp * ald - (-0.5 * c1 * s2a * thd * thd + c4 * sa)
    return np.stack([thd, ald, (c3 * f0 - m12 * f1) / det, (m11 * f1 - m12 * f0) / det], axis=1)


def qube_energy(s: np.ndarray, p: QubeParams) -> np.ndarray:
    """Total energy ``E = 1/2 q_dot^T M(al) q_dot - c4 cos al`` of the model, ``(B, 4) -> (B,)``.

    From the Lagrangian ``L = T - V`` whose Euler-Lagrange equations are :func:`qube_derivative`:
    ``T = 1/2 (c0 + c1 sin^2 al) th_dot^2 + c2 cos al th_dot al_dot + 1/2 c3 al_dot^2`` and
    ``V = -c4 cos al`` (``dV/dal = c4 sin al``, the gravity term).
    """
    c0, c1, c2, c3, c4 = p.c
    al, thd, ald = s[:, 1], s[:, 2], s[:, 3]
    kin = 0.5 * (c0 + c1 * np.sin(al) ** 2) * thd ** 2 + c2 * np.cos(al) * thd * ald + 0.5 * c3 * ald ** 2
    return kin - c4 * np.cos(al)


def qube_limit_action(s: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Applied voltage: the joint-limit spring replaces ``a`` beyond +-1.5 rad moving out [A qube/base.py:112-134].

    ``u_lim = k (relu(th - 1.75) - relu(th - 1.5) - relu(-th - 1.75) + relu(-th - 1.5))``, ``k = 20 V/rad``,
    active when ``th > 1.5, th_dot > 0`` or ``th < -1.5, th_dot < 0``; the result is clipped to +-5 V.
    """
    th_max = (STATE_MAX[0] + TH_LIM_MIN) / 2.0
    k = ACT_MAX / (th_max - TH_LIM_MIN)
    th, thd = s[:, 0], s[:, 2]

    def relu(x: np.ndarray) -> np.ndarray:
        return np.maximum(x, 0.0)

    spring = k * (relu(th - th_max) - relu(th - TH_LIM_MIN) - relu(-th - th_max) + relu(-th - TH_LIM_MIN))
    active = ((th > TH_LIM_MIN) & (thd > 0.0)) | ((th < -TH_LIM_MIN) & (thd < 0.0))
    force = np.where(active, spring, 0.0)[:, None]
    return np.clip(np.where(force != 0.0, force, a), -ACT_MAX, ACT_MAX)


def qube_ctrl_step(s: np.ndarray, a: np.ndarray, p: QubeParams, *, dt: float, n_sub: int,
                   method: str = "euler") -> tuple[np.ndarray, np.ndarray]:
    """One control step: ``n_sub`` times (limit the action on the current state, one substep).

    Returns the next state batch and the last applied voltage batch.
    """
    u = a
    for _ in range(n_sub):
        u = qube_limit_action(s, a)
        s = integrate_step(lambda x, v: qube_derivative(x, v, p), s, u, dt, n_q=2, method=method)
    return s, u


def qube_reward(th: np.ndarray, al_m: np.ndarray, thd: np.ndarray, ald: np.ndarray, a: np.ndarray,
                dt_ctrl: float) -> np.ndarray:
    """``exp(-cost) * dt_ctrl`` with ``cost = al_m^2 + 5e-3 al_dot^2 + 0.1 th^2 + 2e-2 th_dot^2 + 3e-3 a^2``.

    ``al_m`` is the pendulum's angle from upright [A qube/base.py:63-69].
    """
    cost = al_m ** 2 + 5e-3 * ald ** 2 + 0.1 * th ** 2 + 2e-2 * thd ** 2 + 3e-3 * a ** 2
    return np.exp(-cost) * dt_ctrl


def qube_reward_state(s: np.ndarray, a: np.ndarray, dt_ctrl: float) -> np.ndarray:
    """The original reward from a state batch and the raw action batch: ``al_m = (al mod 2 pi) - pi``."""
    al_m = np.mod(s[:, 1], 2.0 * np.pi) - np.pi
    return qube_reward(s[:, 0], al_m, s[:, 2], s[:, 3], a[:, 0], dt_ctrl)


def qube_state_to_obs(s: np.ndarray) -> np.ndarray:
    """``(th, al, th_dot, al_dot) -> (cos th, sin th, cos al, sin al, th_dot, al_dot)``."""
    return np.stack([np.cos(s[:, 0]), np.sin(s[:, 0]), np.cos(s[:, 1]), np.sin(s[:, 1]), s[:, 2], s[:, 3]],
                    axis=1)


def qube_obs_to_state(o: np.ndarray) -> np.ndarray:
    """Inverse of :func:`qube_state_to_obs` with both angles in (-pi, pi] (exact for th inside the box)."""
    return np.stack([np.arctan2(o[:, 1], o[:, 0]), np.arctan2(o[:, 3], o[:, 2]), o[:, 4], o[:, 5]], axis=1)


class QubeEnv(QuanserEnv):
    """Qube-100 swing-up (see the module docstring); batch physics for MPC via :meth:`dynamics`."""

    state_dim = 4

    def __init__(self, *, fs: float = 200.0, fs_ctrl: float = 100.0, params: QubeParams | None = None,
                 integrator: str = "euler", render_mode: str | None = None) -> None:
        super().__init__(fs=fs, fs_ctrl=fs_ctrl, n_sub=check_timing(fs, fs_ctrl), integrator=integrator,
                         render_mode=render_mode)
        self.params = params if params is not None else QubeParams()
        """Physical parameters."""
        self.observation_space = gym.spaces.Box(low=-OBS_MAX.astype(np.float32), high=OBS_MAX.astype(np.float32),
                                                dtype=np.float32)
        self.action_space = gym.spaces.Box(low=-ACT_MAX, high=ACT_MAX, shape=(1,), dtype=np.float32)
        self.state_high = STATE_MAX.copy()
        """State box half-widths; leaving it terminates the episode."""
        self.reward_range = (0.0, self.dt_ctrl)

    # ----- batch interface ---------------------------------------------------------------------
    def dynamics(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Next state batch after one control step (limiter and ``n_sub`` substeps)."""
        s = as_batch(state, 4, "state")
        a = as_batch(action, 1, "action")
        return qube_ctrl_step(s, a, self.params, dt=self.dt, n_sub=self.n_sub, method=self.integrator)[0]

    def state_to_obs(self, state: np.ndarray) -> np.ndarray:
        """Observation batch of a state batch."""
        return qube_state_to_obs(as_batch(state, 4, "state"))

    def obs_to_state(self, obs: np.ndarray) -> np.ndarray:
        """State batch of an observation batch; angles come back wrapped to (-pi, pi]."""
        return qube_obs_to_state(as_batch(obs, 6, "obs"))

    def reward_batch(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> np.ndarray:
        """The step reward from the pre-step observation and the raw action (``next_obs`` is unused).

        Equals the env's reward while ``|th| < pi`` (always inside the state box): ``al mod 2 pi - pi``
        becomes ``atan2(-sin al, -cos al)`` and ``th`` becomes ``atan2(sin th, cos th)``.
        """
        o = as_batch(obs, 6, "obs")
        a = as_batch(action, 1, "action")
        as_batch(next_obs, 6, "next_obs")
        th = np.arctan2(o[:, 1], o[:, 0])
        al_m = np.arctan2(-o[:, 3], -o[:, 2])
        return qube_reward(th, al_m, o[:, 4], o[:, 5], a[:, 0], self.dt_ctrl)

    # ----- gymnasium API -----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        s0 = self._initial_state_option(options, 4)
        if s0 is None:
            s0 = 0.01 * self.np_random.standard_normal(4)
        s = integrate_step(lambda x, v: qube_derivative(x, v, self.params), s0[None, :], np.zeros((1, 1)),
                           self.dt, n_q=2, method=self.integrator)
        self._state, u = qube_ctrl_step(s, np.zeros((1, 1)), self.params, dt=self.dt, n_sub=self.n_sub,
                                        method=self.integrator)
        self._state = self._state[0]
        return self._obs(), {"state": self.state, "applied_action": u[0].copy()}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        a = self._check_action(action)
        s = self._state[None, :]
        reward = float(qube_reward_state(s, a, self.dt_ctrl)[0])
        terminated = not bool(in_box(s, STATE_MAX)[0])
        s_next, u = qube_ctrl_step(s, a, self.params, dt=self.dt, n_sub=self.n_sub, method=self.integrator)
        self._state = s_next[0]
        return self._obs(), reward, terminated, False, {"state": self.state, "applied_action": u[0].copy()}

    def _obs(self) -> np.ndarray:
        return qube_state_to_obs(self._state[None, :])[0].astype(np.float32)
