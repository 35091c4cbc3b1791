"""Quanser 2-DoF ball balancer, as the original ``BallBalancerSim-v0``.

Facts: ``/work/shared/QUANSER_FACTS.md`` section 2 (copy A, ``ball_balancer/base.py`` and
``ball_balancer_sim.py``). 250 Hz, one simulation step per env step (4 ms), 1000 steps (4 s).

- Exact state (8): ``(th_x, th_y, x, y, th_x_dot, th_y_dot, x_dot, y_dot)``: servo (load) shaft angles,
  ball position on the plate, their rates; bounds +-(pi/4, pi/4, 0.15, 0.15, 4 pi, 4 pi, 0.5, 0.5).
- Hidden plate angles ``(a, b)`` (start at 0, forward Euler from the kinematic rates) and the velocity
  filter's internal states complete the full simulation state used by :meth:`BallBalancerEnv.dynamics`:
  ``(th_x, th_y, x, y, th_x_dot, th_y_dot, x_dot, y_dot, a, b, z_th_x, z_th_y, z_x, z_y)`` (14).
- Observation (8): the four positions and their velocities filtered by ``50 s / (s + 50)`` (ZOH at 4 ms),
  started at rest at the reset positions; float32.
- Action ``(V_x, V_y)``, clipped to +-5 V, then the servo dead zone zeroes ``-0.145 <= V_x <= 0.365`` and
  ``-0.125 <= V_y <= 0.325``; the reward's action term sees that processed voltage.
- Reward on the post-step observation: ``exp(-c_max (o^T Q o + u^T R u))``, ``Q = diag(1e-2, 1e-2, 1, 1,
  1e-4, 1e-4, 1e-2, 1e-2)``, ``R = diag(1e-4, 1e-4)``, ``c_max = -ln(1e-4) / (s_max^T Q s_max + u_max^T R u_max)``.
- Terminated when the exact post-step state leaves the state box.
- Reset: ball at radius U(0.7, 0.8) * l_plate / 2, angle U(0, 2 pi), velocity U(-0.025, 0.025) m/s per
  axis, servos at 0, from the env's seeded RNG. ``options={"state": s8}`` replaces it (the original's
  ``init_state``; plate angles start at 0).

Deliberate deviations from the original:
- gymnasium 1.x API (``reset -> (obs, info)``, 5-tuple ``step``); a bad action raises ValueError.
- ``reset`` returns the filter's observation (positions, filtered velocities = 0), not the exact 8-state
  with its true initial velocities, so that every observation is ``state_to_obs`` of the full state.
- The bounds test is element-wise (gymnasium's ``Box.contains`` would reject the float64 state).
- The filter runs in float64 state-space form (the original cast its coefficients to float32, a relative
  change of ~1e-8); the reset sample is not cast to float32. No console printing on termination.
- ``integrator="rk4"`` is offered besides the original semi-implicit Euler (the default).
- The goal is fixed at the origin (the original's ``state_des`` argument is not offered).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from distirl.envs.quanser.base import QuanserEnv
from distirl.envs.quanser.common import DiscreteFilter, as_batch, first_order_velocity_filter, in_box, integrate_step

STATE_MAX = np.array([np.pi / 4, np.pi / 4, 0.15, 0.15, 4 * np.pi, 4 * np.pi, 0.5, 0.5])
"""Exact-state (and observation) box half-widths [A ball_balancer/base.py:41-57]."""
ACT_MAX = np.array([5.0, 5.0])
"""Servo voltage bounds [V]."""
Q_DIAG = np.array([1e-2, 1e-2, 1.0, 1.0, 1e-4, 1e-4, 1e-2, 1e-2])
"""State weights of the quadratic cost."""
R_DIAG = np.array([1e-4, 1e-4])
"""Action weights of the quadratic cost."""
MIN_REW = 1e-4
"""Reward with every state and action component at its bound."""
C_MAX = -np.log(MIN_REW) / (STATE_MAX @ (Q_DIAG * STATE_MAX) + ACT_MAX @ (R_DIAG * ACT_MAX))
"""Cost scale c_max (about 93.109)."""


@dataclass(frozen=True)
class BallBalancerParams:
    """Physical parameters of the ball balancer [A ball_balancer/base.py:222-249]."""

    g: float = 9.81
    """Gravity [m/s^2]."""
    m_ball: float = 0.003
    """Ball mass [kg]."""
    r_ball: float = 0.019625
    """Ball radius [m]."""
    l_plate: float = 0.275
    """Side of the square plate [m]."""
    r_arm: float = 0.0254
    """Servo output gear shaft to the coupled joint [m]."""
    K_g: float = 70.0
    """Gear ratio."""
    eta_g: float = 0.9
    """Gearbox efficiency."""
    eta_m: float = 0.69
    """Motor efficiency."""
    J_l: float = 5.2822e-5
    """Load inertia [kg m^2]."""
    J_m: float = 4.6063e-7
    """Motor armature inertia [kg m^2]."""
    k_m: float = 0.0077
    """Motor torque constant [N m/A] = back-EMF constant [V s/rad]."""
    R_m: float = 2.6
    """Armature resistance [Ohm]."""
    B_eq: float = 0.015
    """Equivalent viscous damping w.r.t. the load [N m s/rad]."""
    c_frict: float = 0.05
    """Ball viscous friction [N s/m]."""
    V_thold_x_pos: float = 0.365
    """Upper edge of the X servo's dead zone [V]."""
    V_thold_x_neg: float = -0.145
    """Lower edge of the X servo's dead zone [V]."""
    V_thold_y_pos: float = 0.325
    """Upper edge of the Y servo's dead zone [V]."""
    V_thold_y_neg: float = -0.125
    """Lower edge of the Y servo's dead zone [V]."""
    ang_offset_a: float = 0.0
    """Constant offset of plate angle a [rad]."""
    ang_offset_b: float = 0.0
    """Constant offset of plate angle b [rad]."""
    simplified_dyn: bool = False
    """Ball without friction, plate-acceleration and centripetal terms (``BallBalancerSimSimpleDyn-v0``)."""

    @property
    def J_ball(self) -> float:
        """Ball inertia 2/5 m r^2 [kg m^2]."""
        return 0.4 * self.m_ball * self.r_ball ** 2

    @property
    def J_eq(self) -> float:
        """Equivalent servo inertia eta_g K_g^2 J_m + J_l [kg m^2]."""
        return self.eta_g * self.K_g ** 2 * self.J_m + self.J_l

    @property
    def c_kin(self) -> float:
        """Rod-plate kinematic coefficient 2 r_arm / l_plate (sin a = c_kin sin th_x)."""
        return 2.0 * self.r_arm / self.l_plate

    @property
    def A_m(self) -> float:
        """Servo input gain eta_g K_g eta_m k_m / R_m [N m/V]."""
        return self.eta_g * self.K_g * self.eta_m * self.k_m / self.R_m

    @property
    def B_eq_v(self) -> float:
        """Servo damping incl. back-EMF (eta_g K_g^2 eta_m k_m^2 + B_eq R_m) / R_m [N m s/rad]."""
        return (self.eta_g * self.K_g ** 2 * self.eta_m * self.k_m ** 2 + self.B_eq * self.R_m) / self.R_m

    @property
    def zeta(self) -> float:
        """Combined ball inertia m r^2 + J_ball [kg m^2]."""
        return self.m_ball * self.r_ball ** 2 + self.J_ball


def ball_process_action(a: np.ndarray, p: BallBalancerParams) -> np.ndarray:
    """Clip to +-5 V, then zero each voltage inside its servo's dead zone [A ball_balancer/base.py:251-314]."""
    u = np.clip(a, -ACT_MAX, ACT_MAX)
    dead_x = (u[:, 0] >= p.V_thold_x_neg) & (u[:, 0] <= p.V_thold_x_pos)
    dead_y = (u[:, 1] >= p.V_thold_y_neg) & (u[:, 1] <= p.V_thold_y_pos)
    return np.stack([np.where(dead_x, 0.0, u[:, 0]), np.where(dead_y, 0.0, u[:, 1])], axis=1)


def ball_derivative(s: np.ndarray, u: np.ndarray, p: BallBalancerParams) -> np.ndarray:
    """``ds/dt`` of the 10-d physics state ``(th_x, th_y, x, y, rates (4), a, b)`` at processed voltages ``u``.

    Servos ``th_dd = (A_m V - B_eq_v th_dot) / J_eq``; plate rates ``a_dot = c_kin th_x_dot cos th_x / cos a``,
    ``b_dot = -c_kin th_y_dot cos th_y / cos b``; ball (full model)
    ``x_dd = (-c_frict r^2 x_dot - J_ball r a_dd + m r^2 x a_dot^2 + c_kin m g r^2 sin th_x) / zeta``
    (and y with b, th_y) [A ball_balancer/base.py:251-314].
    """
    thx, thy, x, y = s[:, 0], s[:, 1], s[:, 2], s[:, 3]
    thxd, thyd, xd, yd = s[:, 4], s[:, 5], s[:, 6], s[:, 7]
    a = s[:, 8] + p.ang_offset_a
    b = s[:, 9] + p.ang_offset_b
    ck, r, m = p.c_kin, p.r_ball, p.m_ball
    thxdd = (p.A_m * u[:, 0] - p.B_eq_v * thxd) / p.J_eq
    thydd = (p.A_m * u[:, 1] - p.B_eq_v * thyd) / p.J_eq
    ad = ck * thxd * np.cos(thx) / np.cos(a)
    bd = -ck * thyd * np.cos(thy) / np.cos(b)
    grav = ck * m * p.g * r * r
    if p.simplified_dyn:
        xdd = grav * np.sin(thx) / p.zeta
        ydd = grav * np.sin(thy) / p.zeta
    else:
        add = (ck * (thxdd * np.cos(thx) - thxd ** 2 * np.sin(thx)) + ad ** 2 * np.sin(a)) / np.cos(a)
        bdd = (ck * (-thydd * np.cos(thy) + thyd ** 2 * np.sin(thy)) + bd ** 2 * np.sin(b)) / np.cos(b)
        xdd = (-p.c_frict * r * r * xd - p.J_ball * r * add + m * r * r * x * ad ** 2 + grav * np.sin(thx)) / p.zeta
        ydd = (-p.c_frict * r * r * yd - p.J_ball * r * bdd + m * r * r * y * bd ** 2 + grav * np.sin(thy)) / p.zeta
    return np.stack([thxd, thyd, xd, yd, thxdd, thydd, xdd, ydd, ad, bd], axis=1)


def ball_static_plate_energy(s: np.ndarray, p: BallBalancerParams) -> np.ndarray:
    """Energy of servos plus ball, ``(B, >=8) -> (B,)``, a constant of motion only while the plate is still.

    With the plate held still (servo rates 0, no friction) the ball's equation is
    ``(zeta / r^2) x_dd = m g c_kin sin th_x``: the Lagrangian of kinetic energy
    ``1/2 (m + J_ball / r^2) v^2`` (rolling) and potential ``-m g c_kin (x sin th_x + y sin th_y)``.
    The servos add ``1/2 J_eq (th_x_dot^2 + th_y_dot^2)``.
    """
    m_eff = p.zeta / p.r_ball ** 2
    kin = 0.5 * m_eff * (s[:, 6] ** 2 + s[:, 7] ** 2) + 0.5 * p.J_eq * (s[:, 4] ** 2 + s[:, 5] ** 2)
    pot = -p.m_ball * p.g * p.c_kin * (s[:, 2] * np.sin(s[:, 0]) + s[:, 3] * np.sin(s[:, 1]))
    return kin + pot


def ball_ctrl_step(s: np.ndarray, a: np.ndarray, p: BallBalancerParams, filt: DiscreteFilter, *, dt: float,
                   method: str = "euler") -> tuple[np.ndarray, np.ndarray]:
    """One env step of the 14-d full state; returns the next full state and the processed voltages.

    Physics: one integrator step of :func:`ball_derivative`; filter: ``z' = Ad z + Bd p`` with the
    pre-step positions, so the observation of a full state is ``(p, C z + D p)``.
    """
    u = ball_process_action(a, p)
    phys = integrate_step(lambda x, v: ball_derivative(x, v, p), s[:, :10], u, dt, n_q=4, method=method)
    z = filt.update(s[:, 10:14, None], s[:, :4])[..., 0]
    return np.concatenate([phys, z], axis=1), u


def ball_state_to_obs(s: np.ndarray, filt: DiscreteFilter) -> np.ndarray:
    """Observation ``(positions, filtered velocities)`` of a 14-d full-state batch."""
    pos = s[:, :4]
    return np.concatenate([pos, filt.output(s[:, 10:14, None], pos)], axis=1)


def ball_reward(next_obs: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``exp(-c_max (o^T Q o + u^T R u))`` of post-step observations and processed voltages (goal 0)."""
    cost = (next_obs ** 2) @ Q_DIAG + (u ** 2) @ R_DIAG
    return np.exp(-C_MAX * cost)


class BallBalancerEnv(QuanserEnv):
    """Ball balancer (see the module docstring); batch physics for MPC via :meth:`dynamics`."""

    state_dim = 14

    def __init__(self, *, fs: float = 250.0, params: BallBalancerParams | None = None,
                 integrator: str = "euler", render_mode: str | None = None) -> None:
        if fs <= 0:
            raise ValueError(f"fs must be > 0, got {fs}")
        super().__init__(fs=fs, fs_ctrl=fs, n_sub=1, integrator=integrator, render_mode=render_mode)
        self.params = params if params is not None else BallBalancerParams()
        """Physical parameters."""
        self.filter = first_order_velocity_filter(self.dt)
        """Velocity filter 50 s / (s + 50) at dt."""
        high = STATE_MAX.astype(np.float32)
        self.observation_space = gym.spaces.Box(low=-high, high=high, dtype=np.float32)
        self.action_space = gym.spaces.Box(low=-ACT_MAX.astype(np.float32), high=ACT_MAX.astype(np.float32),
                                           dtype=np.float32)
        self.state_high = STATE_MAX.copy()
        """Box half-widths of the exact 8-state; leaving it terminates the episode."""
        self.reward_range = (0.0, 1.0)

    # ----- batch interface ---------------------------------------------------------------------
    def dynamics(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Next 14-d full-state batch after one env step."""
        s = as_batch(state, 14, "state")
        a = as_batch(action, 2, "action")
        return ball_ctrl_step(s, a, self.params, self.filter, dt=self.dt, method=self.integrator)[0]

    def state_to_obs(self, state: np.ndarray) -> np.ndarray:
        """Observation batch (positions, filtered velocities) of a full-state batch."""
        return ball_state_to_obs(as_batch(state, 14, "state"), self.filter)

    def obs_to_state(self, obs: np.ndarray) -> np.ndarray:
        """A full state reproducing ``obs``: true velocities := filtered ones, plate angles from the kinematics
        ``sin a = c_kin sin th_x``, ``sin b = -c_kin sin th_y`` (approximations of the hidden parts)."""
        o = as_batch(obs, 8, "obs")
        ck = self.params.c_kin
        a = np.arcsin(ck * np.sin(o[:, 0])) - self.params.ang_offset_a
        b = -np.arcsin(ck * np.sin(o[:, 1])) - self.params.ang_offset_b
        z = self.filter.state_from_output(o[:, 4:8], o[:, :4])[..., 0]
        return np.concatenate([o, a[:, None], b[:, None], z], axis=1)

    def reward_batch(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> np.ndarray:
        """The step reward from the post-step observation and the (clipped, dead-zoned) action."""
        as_batch(obs, 8, "obs")
        u = ball_process_action(as_batch(action, 2, "action"), self.params)
        return ball_reward(as_batch(next_obs, 8, "next_obs"), u)

    # ----- gymnasium API -----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        s8 = self._initial_state_option(options, 8)
        if s8 is None:
            half = self.params.l_plate / 2.0
            rho = self.np_random.uniform(0.7 * half, 0.8 * half)
            phi = self.np_random.uniform(0.0, 2.0 * np.pi)
            vel = self.np_random.uniform(-0.025, 0.025, size=2)
            s8 = np.array([0.0, 0.0, rho * np.cos(phi), rho * np.sin(phi), 0.0, 0.0, vel[0], vel[1]])
        z0 = self.filter.rest_state(s8[:4])[..., 0]
        self._state = np.concatenate([s8, np.zeros(2), z0])
        return self._obs_f64().astype(np.float32), {"state": self.state}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        a = self._check_action(action)
        s_next, u = ball_ctrl_step(self._state[None, :], a, self.params, self.filter, dt=self.dt,
                                   method=self.integrator)
        self._state = s_next[0]
        obs = self._obs_f64()
        reward = float(ball_reward(obs[None, :], u)[0])
        terminated = not bool(in_box(s_next[:, :8], STATE_MAX)[0])
        return obs.astype(np.float32), reward, terminated, False, {"state": self.state,
                                                                   "applied_action": u[0].copy()}

    def _obs_f64(self) -> np.ndarray:
        return ball_state_to_obs(self._state[None, :], self.filter)[0]
