"""Tests of the Quanser trio: physics invariants, batch/step agreement, spaces, seeding, gymnasium checks.

Facts checked against: /work/shared/QUANSER_FACTS.md (cited as "facts §n").
"""
from __future__ import annotations

import math
import warnings
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import distirl.envs  # noqa: F401  (registers the ids)
from distirl.envs.quanser import (
    BallBalancerEnv,
    BallBalancerParams,
    CartpoleParams,
    CartpoleSwingEnv,
    QubeEnv,
    QubeParams,
)
from distirl.envs.quanser.ball_balancer import ball_derivative, ball_static_plate_energy
from distirl.envs.quanser.cartpole import cartpole_derivative, cartpole_energy, cartpole_momentum
from distirl.envs.quanser.common import first_order_velocity_filter, zoh_filter
from distirl.envs.quanser.qube import qube_derivative, qube_energy, qube_limit_action

IDS = ["distirl/Qube-v0", "distirl/BallBalancer-v0", "distirl/CartpoleSwing-v0", "distirl/CartpoleSwingLong-v0"]


def _make(env_id: str, **kwargs) -> gym.Env:
    return gym.make(env_id, **kwargs)


def _rollout(env: gym.Env, seed: int, hold: int, n_max: int | None = None):
    """Random rollout with actions held for ``hold`` steps; returns per-step records."""
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    u = env.unwrapped
    rec = {"obs": [obs], "state": [u.state], "act": [], "rew": [], "term": [], "trunc": []}
    a = None
    t = 0
    while True:
        if t % hold == 0:
            lo, hi = env.action_space.low, env.action_space.high
            a = rng.uniform(lo, hi).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        for k, v in (("obs", obs), ("state", u.state), ("act", a), ("rew", r), ("term", term), ("trunc", trunc)):
            rec[k].append(v)
        t += 1
        if term or trunc or (n_max is not None and t >= n_max):
            break
    return {k: np.array(v) for k, v in rec.items()}


# ----- registration and timing (facts §1.1, §2.1, §3.1) ---------------------------------------

@pytest.mark.parametrize("env_id,steps,dt_ctrl,n_sub", [
    ("distirl/Qube-v0", 600, 0.01, 2), ("distirl/BallBalancer-v0", 1000, 0.004, 1),
    ("distirl/CartpoleSwing-v0", 2000, 0.002, 1), ("distirl/CartpoleSwingLong-v0", 10000, 0.002, 1)])
def test_registration_and_timing(env_id, steps, dt_ctrl, n_sub):
    env = _make(env_id)
    assert env.spec.max_episode_steps == steps
    assert math.isclose(env.unwrapped.dt_ctrl, dt_ctrl) and env.unwrapped.n_sub == n_sub
    assert env.unwrapped.action_space.shape == ((2,) if "Ball" in env_id else (1,))


# ----- velocity filter (facts §0) --------------------------------------------------------------

@pytest.mark.parametrize("dt", [0.002, 0.004, 0.01])
def test_first_order_filter_matches_zoh_recursion(dt):
    """v_k = exp(-50 dt) v_{k-1} + 50 (p_k - p_{k-1}), started at rest at p_0."""
    rng = np.random.default_rng(1)
    p = np.cumsum(rng.normal(size=(300, 3)), axis=0)
    f = first_order_velocity_filter(dt)
    z = f.rest_state(p[0])
    e = math.exp(-50.0 * dt)
    v_ref = np.zeros(3)
    for k in range(300):
        v = f.output(z, p[k])
        if k > 0:
            v_ref = e * v_ref + 50.0 * (p[k] - p[k - 1])
        np.testing.assert_allclose(v, v_ref, rtol=1e-9, atol=1e-9)
        z = f.update(z, p[k])


def test_second_order_filter_matches_published_coefficients():
    """B's cartpole filter w^2 s / (s^2 + 2 zeta w s + w^2) at 2 ms: b, a as listed in facts §3.7."""
    w, zeta = 62.8318, 0.9
    f = zoh_filter((w * w, 0.0), (1.0, 2 * zeta * w, w * w), 0.002)
    b, a = (0.0, 7.04781, -7.04781), (1.0, -1.783449, 0.797563)
    u = np.random.default_rng(2).normal(size=400)
    z = np.zeros(2)
    y = np.empty(400)
    for k in range(400):
        y[k] = f.output(z, u[k])
        z = f.update(z, u[k])
    y_ref = np.zeros(400)
    for k in range(400):
        acc = sum(b[i] * u[k - i] for i in range(3) if k - i >= 0)
        y_ref[k] = acc - sum(a[i] * y_ref[k - i] for i in (1, 2) if k - i >= 0)
    np.testing.assert_allclose(y, y_ref, atol=2e-4 * np.abs(y_ref).max())


def test_ball_balancer_observation_is_filtered_positions():
    env = _make("distirl/BallBalancer-v0")
    rec = _rollout(env, seed=4, hold=10, n_max=300)
    pos = rec["state"][:, :4]
    e = math.exp(-50.0 * env.unwrapped.dt)
    v = np.zeros(4)
    for k in range(1, len(pos)):
        v = e * v + 50.0 * (pos[k] - pos[k - 1])
        np.testing.assert_allclose(rec["obs"][k, 4:], v, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(rec["obs"][k, :4], pos[k], rtol=1e-6, atol=1e-7)


# ----- equations of motion against independent forms --------------------------------------------

def test_qube_and_cartpole_derivatives_match_linear_solve():
    """Explicit 2x2 inverses against a per-sample np.linalg.solve of M q_dd = f (facts §1.4, §3.4)."""
    rng = np.random.default_rng(5)
    s = rng.uniform(-3, 3, size=(16, 4))
    u = rng.uniform(-5, 5, size=(16, 1))
    qp = QubeParams()
    c0, c1, c2, c3, c4 = qp.c
    d = qube_derivative(s, u, qp)
    for i in range(16):
        th, al, thd, ald = s[i]
        m = np.array([[c0 + c1 * math.sin(al) ** 2, c2 * math.cos(al)], [c2 * math.cos(al), c3]])
        tau = qp.km * (u[i, 0] - qp.km * thd) / qp.Rm
        f = [tau - qp.Dr * thd - c1 * math.sin(2 * al) * thd * ald + c2 * math.sin(al) * ald ** 2,
             -qp.Dp * ald + 0.5 * c1 * math.sin(2 * al) * thd ** 2 - c4 * math.sin(al)]
        np.testing.assert_allclose(d[i, 2:], np.linalg.solve(m, f), rtol=1e-10)
        np.testing.assert_allclose(d[i, :2], [thd, ald])
    for cp in (CartpoleParams.for_pole(False), CartpoleParams.for_pole(True)):
        d = cartpole_derivative(s, u, cp)
        for i in range(16):
            x, th, xd, thd = s[i]
            m = np.array([[cp.mp + cp.Jeq, cp.mp * cp.pl * math.cos(th)],
                          [cp.mp * cp.pl * math.cos(th), cp.Jp + cp.mp * cp.pl ** 2]])
            force = 1.72354331 * u[i, 0] - 7.72356398 * xd       # facts §3.4 (rounded)
            f = [force - cp.Beq * xd - cp.mp * cp.pl * math.sin(th) * thd ** 2,
                 -cp.Bp * thd - cp.mp * cp.pl * cp.g * math.sin(th)]
            np.testing.assert_allclose(d[i, 2:], np.linalg.solve(m, f), rtol=1e-6, atol=1e-8)


def test_ball_derivative_matches_reduced_coefficients():
    """Ball: x_dd = -(c_frict / 1.4 m) x_dot - (2/7) r a_dd + (5/7) x a_dot^2 + (5/7) c_kin g sin th_x (facts §2.4)."""
    rng = np.random.default_rng(6)
    p = BallBalancerParams()
    s = np.concatenate([rng.uniform(-0.7, 0.7, (16, 2)), rng.uniform(-0.15, 0.15, (16, 2)),
                        rng.uniform(-6, 6, (16, 2)), rng.uniform(-0.5, 0.5, (16, 2)),
                        rng.uniform(-0.1, 0.1, (16, 2))], axis=1)
    u = rng.uniform(-5, 5, (16, 2))
    d = ball_derivative(s, u, p)
    gain, damp = 61.7687, 40.4904                      # facts §2.4: rad/s^2 per V, 1/s
    np.testing.assert_allclose(d[:, 4:6], gain * u - damp * s[:, 4:6], rtol=1e-4)
    ck = 0.184727
    a, thx, thxd = s[:, 8], s[:, 0], s[:, 4]
    ad = ck * thxd * np.cos(thx) / np.cos(a)
    add = (ck * (d[:, 4] * np.cos(thx) - thxd ** 2 * np.sin(thx)) + ad ** 2 * np.sin(a)) / np.cos(a)
    xdd = (-(0.05 / (1.4 * 0.003)) * s[:, 6] - (2 / 7) * 0.019625 * add + (5 / 7) * s[:, 2] * ad ** 2
           + 1.29441 * np.sin(thx))
    np.testing.assert_allclose(d[:, 8], ad, rtol=1e-5)
    np.testing.assert_allclose(d[:, 6], xdd, rtol=1e-4, atol=1e-6)


def test_qube_action_limiter_closed_form():
    """Inside 1.5 < th <= 1.75 moving out: -20 (th - 1.5) V; beyond: -5 V; moving in: the command (facts §1.4)."""
    th = np.array([1.6, 1.8, 1.6, -1.6, -1.9, 0.3, 1.6])
    thd = np.array([1.0, 1.0, -1.0, -1.0, -1.0, 1.0, 0.0])
    s = np.stack([th, np.zeros(7), thd, np.zeros(7)], axis=1)
    a = np.full((7, 1), 3.0)
    expected = [-2.0, -5.0, 3.0, 2.0, 5.0, 3.0, 3.0]
    np.testing.assert_allclose(qube_limit_action(s, a)[:, 0], expected, atol=1e-12)
    np.testing.assert_allclose(qube_limit_action(s[5:6], np.array([[9.0]]))[:, 0], [5.0])


# ----- rest, energy ----------------------------------------------------------------------------

@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_zero_input_from_rest_stays_at_rest(integrator):
    envs = [(QubeEnv(integrator=integrator), np.zeros(4), np.zeros(1)),
            (BallBalancerEnv(integrator=integrator), np.zeros(8), np.zeros(2)),
            (CartpoleSwingEnv(integrator=integrator, action_noise=0.0), np.zeros(4), np.zeros(1)),
            (CartpoleSwingEnv(long_pole=True, integrator=integrator, action_noise=0.0), np.zeros(4), np.zeros(1))]
    for env, s0, a0 in envs:
        obs0, _ = env.reset(seed=0, options={"state": s0})
        for _ in range(300):
            obs, _, term, _, _ = env.step(a0)
            assert not term
            np.testing.assert_array_equal(obs, obs0)
        np.testing.assert_array_equal(env.state, np.zeros(env.state_dim))
    noisy = CartpoleSwingEnv()                       # default 1e-6 V noise: still at rest to ~1e-9
    noisy.reset(seed=0, options={"state": np.zeros(4)})
    for _ in range(2000):
        noisy.step(np.zeros(1))
    assert np.abs(noisy.state).max() < 1e-6


def _energy_drift(step, energy, s0, n):
    e0 = energy(s0)
    s = s0
    worst = 0.0
    for _ in range(n):
        s = step(s)
        worst = max(worst, float(np.max(np.abs(energy(s) - e0))))
    return worst, s


def test_qube_energy_conserved_without_friction_rk4():
    """Energy and the arm's momentum stay constant over 1 s; the energy error shrinks at 4th order in dt."""
    p = QubeParams(Dr=0.0, Dp=0.0, km=0.0)
    rng = np.random.default_rng(7)
    s0 = np.stack([rng.uniform(-1, 1, 8), rng.uniform(-np.pi, np.pi, 8), rng.uniform(-4, 4, 8),
                   rng.uniform(-8, 8, 8)], axis=1)       # reaches |al_dot| ~ 18 rad/s
    a = np.zeros((8, 1))
    scale = p.c[4]                                     # c4 = 1/2 Mp Lp g, the potential-energy scale
    drift = {}
    for fs in (200.0, 800.0):
        env = QubeEnv(fs=fs, params=p, integrator="rk4")
        drift[fs], s1 = _energy_drift(lambda s: env.dynamics(s, a), lambda s: qube_energy(s, p), s0, 100)
    assert drift[200.0] < 1e-4 * scale and drift[800.0] < 5e-7 * scale, (drift, scale)
    assert drift[200.0] / drift[800.0] > 100             # 4th order: 4^4 = 256 ideally
    assert np.abs(s1 - s0).max() > 0.1                 # it moved
    c0, c1, c2, c3, _ = p.c                            # th is cyclic: dL/dth_dot is conserved too

    def p_th(s):
        return (c0 + c1 * np.sin(s[:, 1]) ** 2) * s[:, 2] + c2 * np.cos(s[:, 1]) * s[:, 3]
    np.testing.assert_allclose(p_th(s1), p_th(s0), atol=1e-9)
    euler = QubeEnv(params=p)                          # semi-implicit Euler: much larger error
    drift_e, _ = _energy_drift(lambda s: euler.dynamics(s, a), lambda s: qube_energy(s, p), s0, 100)
    assert drift_e > 100 * drift[200.0]


def test_qube_energy_dissipates_with_default_damping():
    env = QubeEnv(integrator="rk4")
    s = np.array([[0.2, 2.5, 1.0, 0.0]])
    e_prev = qube_energy(s, env.params)[0]
    for _ in range(100):
        s = env.dynamics(s, np.zeros((1, 1)))
        e = qube_energy(s, env.params)[0]
        assert e <= e_prev + 1e-12
        e_prev = e
    assert e_prev < qube_energy(np.array([[0.2, 2.5, 1.0, 0.0]]), env.params)[0] - 1e-6


@pytest.mark.parametrize("long_pole", [False, True])
def test_cartpole_energy_conserved_without_friction_rk4(long_pole):
    p = replace(CartpoleParams.for_pole(long_pole), Beq=0.0, Bp=0.0, Km=0.0, centripetal_sign=1.0)
    env = CartpoleSwingEnv(long_pole=long_pole, params=p, integrator="rk4")
    rng = np.random.default_rng(8)
    s0 = np.stack([np.zeros(8), rng.uniform(-np.pi, np.pi, 8), rng.uniform(-1, 1, 8), rng.uniform(-5, 5, 8)], 1)
    a = np.zeros((8, 1))
    scale = p.mp * p.g * p.pl
    steps = int(round(1.0 / env.dt_ctrl))
    drift, s1 = _energy_drift(lambda s: env.dynamics(s, a), lambda s: cartpole_energy(s, p), s0, steps)
    assert drift < 1e-8 * scale, drift / scale
    np.testing.assert_allclose(cartpole_momentum(s1, p), cartpole_momentum(s0, p), atol=1e-10)
    # Copy A's sign of the centripetal term (the default) is not the Lagrangian one: energy is not conserved.
    env_a = CartpoleSwingEnv(long_pole=long_pole, params=replace(p, centripetal_sign=-1.0), integrator="rk4")
    drift_a, _ = _energy_drift(lambda s: env_a.dynamics(s, a), lambda s: cartpole_energy(s, p), s0, steps)
    assert drift_a > 1e-3 * scale


def test_ball_energy_conserved_on_still_plate_rk4():
    p = BallBalancerParams(k_m=0.0, B_eq=0.0, c_frict=0.0)
    env = BallBalancerEnv(params=p, integrator="rk4")
    rng = np.random.default_rng(9)
    n = 8
    s0 = np.zeros((n, 14))
    s0[:, 0:2] = rng.uniform(-0.5, 0.5, (n, 2))      # tilted, still servos
    s0[:, 2:4] = rng.uniform(-0.1, 0.1, (n, 2))
    s0[:, 6:8] = rng.uniform(-0.3, 0.3, (n, 2))
    s0[:, 8] = np.arcsin(p.c_kin * np.sin(s0[:, 0]))
    s0[:, 9] = -np.arcsin(p.c_kin * np.sin(s0[:, 1]))
    a = np.zeros((n, 2))
    scale = p.m_ball * p.g * 0.15
    drift, s1 = _energy_drift(lambda s: env.dynamics(s, a), lambda s: ball_static_plate_energy(s, p), s0, 250)
    assert drift < 1e-9 * scale, drift / scale
    assert np.abs(s1[:, 2:4] - s0[:, 2:4]).max() > 0.05


# ----- rewards ---------------------------------------------------------------------------------

def _random_obs(env, rng, n):
    u = env.unwrapped
    if isinstance(u, QubeEnv):
        s = np.stack([rng.uniform(-2, 2, n), rng.uniform(-np.pi, np.pi, n), rng.uniform(-30, 30, n),
                      rng.uniform(-40, 40, n)], 1)
        return u.state_to_obs(s)
    if isinstance(u, BallBalancerEnv):
        return rng.uniform(-1, 1, (n, 8)) * u.state_high
    s = np.stack([rng.uniform(-0.4, 0.4, n), rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n),
                  rng.uniform(-20, 20, n)], 1)
    return u.state_to_obs(s)


@pytest.mark.parametrize("env_id,upright", [
    ("distirl/Qube-v0", [0.0, np.pi, 0.0, 0.0]), ("distirl/BallBalancer-v0", [0.0] * 8),
    ("distirl/CartpoleSwing-v0", [0.0, np.pi, 0.0, 0.0]), ("distirl/CartpoleSwingLong-v0", [0.0, -np.pi, 0, 0])])
def test_upright_state_gives_maximum_reward(env_id, upright):
    env = _make(env_id)
    u = env.unwrapped
    r_max = u.reward_range[1]
    zero = np.zeros(env.action_space.shape)
    obs, _ = env.reset(seed=0, options={"state": np.array(upright)})   # the reset's substeps keep it upright
    obs1, r, _, _, _ = env.step(zero)
    assert math.isclose(r, r_max, rel_tol=1e-12)
    assert math.isclose(u.reward_batch(obs, zero, obs1)[0], r_max, rel_tol=1e-7)
    rng = np.random.default_rng(10)
    obs = _random_obs(env, rng, 2000)
    acts = rng.uniform(env.action_space.low, env.action_space.high, (2000,) + env.action_space.shape)
    rew = u.reward_batch(obs, acts, obs)
    assert np.all(rew < r_max) and np.all(rew > 0 if "Cartpole" not in env_id else rew >= 0)


def test_ball_reward_sees_dead_zoned_action():
    env = BallBalancerEnv()
    o = np.zeros((3, 8))
    r = env.reward_batch(o, np.array([[0.3, 0.3], [0.4, 0.0], [-0.1, -0.13]]), o)
    assert r[0] == 1.0 and r[2] < 1.0 and r[1] < 1.0
    assert math.isclose(r[1], math.exp(-env_c_max() * 1e-4 * 0.16))


def env_c_max() -> float:
    s_max = np.array([np.pi / 4, np.pi / 4, 0.15, 0.15, 4 * np.pi, 4 * np.pi, 0.5, 0.5])
    q = np.array([1e-2, 1e-2, 1, 1, 1e-4, 1e-4, 1e-2, 1e-2])
    return -math.log(1e-4) / (float(s_max @ (q * s_max)) + 2 * 1e-4 * 25)


# ----- rollouts: spaces, seeding, batch agreement ------------------------------------------------

@pytest.mark.parametrize("env_id", IDS)
def test_observations_in_declared_space(env_id):
    env = _make(env_id)
    space = env.observation_space
    high = getattr(env.unwrapped, "state_high", None)
    for seed, hold in [(0, 1), (1, 25)]:
        rec = _rollout(env, seed, hold, n_max=3000)
        for k, obs in enumerate(rec["obs"]):
            if space.contains(obs):
                continue
            # As the originals: only the observation of a state outside the state box may leave the space,
            # and the episode terminates at that step (ball balancer) or at the next (Qube, one step late).
            assert high is not None, (env_id, k, obs)
            assert not np.all(np.abs(rec["state"][k][:high.size]) <= high), (env_id, k)
            assert k >= len(rec["obs"]) - 2 and rec["term"][-1], (env_id, k, len(rec["obs"]))


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_episode(env_id):
    recs = [_rollout(_make(env_id), seed, 5, n_max=400) for seed in (3, 3, 4)]
    for key in ("obs", "rew", "term", "state"):
        np.testing.assert_array_equal(recs[0][key], recs[1][key])
    assert not np.array_equal(recs[0]["obs"][0], recs[2]["obs"][0])


@pytest.mark.parametrize("env_id", IDS)
def test_check_env_passes(env_id):
    known = ("symmetric and normalized", "minimum value is -infinity", "maximum value is infinity")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(_make(env_id).unwrapped)
    unexpected = [str(w.message) for w in caught if not any(k in str(w.message) for k in known)]
    assert not unexpected, unexpected


@pytest.mark.parametrize("env_id", IDS)
def test_batch_dynamics_and_reward_agree_with_step(env_id):
    kwargs = {"action_noise": 0.0} if "Cartpole" in env_id else {}
    env = _make(env_id, **kwargs)
    u = env.unwrapped
    rec = _rollout(env, seed=11, hold=3, n_max=400)
    n = len(rec["act"])
    states, nxt, acts = rec["state"][:n], rec["state"][1:n + 1], rec["act"].astype(np.float64)
    valid = ~rec["term"]
    pred = u.dynamics(states[valid], acts[valid])      # one batch of states from different times
    np.testing.assert_allclose(pred, nxt[valid], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(u.state_to_obs(nxt), rec["obs"][1:n + 1], rtol=1e-6, atol=1e-6)
    rew = u.reward_batch(rec["obs"][:n], acts, rec["obs"][1:n + 1])
    np.testing.assert_allclose(rew[valid], rec["rew"][valid], rtol=2e-5, atol=2e-7)   # float32 obs
    back = u.state_to_obs(u.obs_to_state(rec["obs"][1:n + 1].astype(np.float64)))
    np.testing.assert_allclose(back, rec["obs"][1:n + 1], rtol=1e-5, atol=1e-6)


def test_qube_reset_runs_three_substeps_from_the_sample():
    env = QubeEnv()
    s0 = np.array([0.01, -0.02, 0.03, 0.01])
    obs, info = env.reset(seed=0, options={"state": s0})
    ref = s0[None, :]
    for _ in range(3):                                # limiter inactive near 0: three plain substeps
        d = qube_derivative(ref, np.zeros((1, 1)), env.params)
        v = ref[:, 2:] + env.dt * d[:, 2:]
        ref = np.concatenate([ref[:, :2] + env.dt * v, v], axis=1)
    np.testing.assert_allclose(info["state"], ref[0], rtol=1e-12)


def test_bad_input_is_rejected():
    env = QubeEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="index 0"):
        env.step(np.array([np.nan]))
    with pytest.raises(ValueError, match="integrator"):
        QubeEnv(integrator="rk45")
    with pytest.raises(ValueError, match="multiple"):
        QubeEnv(fs=250, fs_ctrl=100)
    with pytest.raises(ValueError, match=r"\(B, 14\)"):
        BallBalancerEnv().dynamics(np.zeros((3, 8)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="unknown keys"):
        CartpoleSwingEnv().reset(options={"state": np.zeros(4), "x": 1})
