"""TabularMDP validation, gridworld/objectworld generators, exact planning and the shared value iteration,
against plain loops; the tabular demonstrations contract."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from distirl import bellman
from distirl.envs.gridworld import (
    GridworldSpec,
    ObjectworldSpec,
    grid_transitions,
    gridworld,
    objectworld,
    objectworld_layout,
)
from distirl.envs.tabular_mdp import MDPError, TabularMDP, validate_trajectories
from distirl.irl.exact_mdp import greedy_policy, policy_value, state_occupancy, value_iteration
from distirl.irl.reward_metrics import expected_value_difference
from distirl.irl.tabular_demos import empirical_svf, expert_policy, sample_trajectories
from distirl.tabular import dp
from distirl.types import TabularDemonstrations


def random_mdp(S=5, A=3, K=4, seed=0, discount=0.9, horizon=6) -> TabularMDP:
    rng = np.random.default_rng(seed)
    P = rng.random((S, A, S)) ** 3
    P /= P.sum(axis=2, keepdims=True)
    p0 = rng.random(S)
    return TabularMDP(P=P, features=rng.normal(size=(S, K)), discount=discount, horizon=horizon,
                      p0=p0 / p0.sum(), true_reward=rng.normal(size=S))


def test_rows_not_summing_to_one_name_array_and_index():
    mdp = random_mdp()
    P = mdp.P.copy()
    P[3, 1, 0] += 0.2
    with pytest.raises(MDPError, match=r"'P'.*P\[3, 1, :\]"):
        TabularMDP(P=P, features=mdp.features, discount=0.9, horizon=3, p0=mdp.p0)


def test_negative_probability_and_bad_shapes():
    mdp = random_mdp()
    P = mdp.P.copy()
    P[2, 0, 1] = -0.1
    P[2, 0, 0] += 0.1
    with pytest.raises(MDPError, match=r"negative.*\(2, 0, 1\)"):
        TabularMDP(P=P, features=mdp.features, discount=0.9, horizon=3, p0=mdp.p0)
    with pytest.raises(MDPError, match="'features'.*S=5"):
        TabularMDP(P=mdp.P, features=np.zeros((4, 2)), discount=0.9, horizon=3, p0=mdp.p0)
    with pytest.raises(MDPError, match="'p0'"):
        TabularMDP(P=mdp.P, features=mdp.features, discount=0.9, horizon=3, p0=np.ones(5))
    with pytest.raises(MDPError, match="discount"):
        TabularMDP(P=mdp.P, features=mdp.features, discount=1.0, horizon=3, p0=mdp.p0)
    with pytest.raises(MDPError, match="'w'"):
        mdp.reward_from_weights(np.zeros(7))


def test_trajectories_outside_grid_name_the_index():
    mdp = random_mdp()
    states = np.zeros((3, 4), dtype=int)
    states[2, 1] = 5
    with pytest.raises(MDPError, match=r"'states' index \(2, 1\): state 5"):
        validate_trajectories(mdp, states)
    with pytest.raises(MDPError, match=r"'actions' index \(0, 3\)"):
        acts = np.zeros((3, 4), dtype=int)
        acts[0, 3] = 3
        validate_trajectories(mdp, np.zeros((3, 4), dtype=int), acts)


def test_save_load_roundtrip(tmp_path):
    mdp = random_mdp()
    mdp.save(str(tmp_path / "mdp.npz"))
    back = TabularMDP.load(str(tmp_path / "mdp.npz"))
    assert np.array_equal(back.P, mdp.P) and np.array_equal(back.true_reward, mdp.true_reward)
    assert back.discount == mdp.discount and back.horizon == mdp.horizon


def test_grid_transitions_match_hand_rules():
    n, slip = 3, 0.2
    P = grid_transitions(n, slip, 4)
    # centre cell 4, action right (3) -> cell 5 with 1 - slip + slip/4; up/down/left each slip/4
    assert P[4, 3, 5] == pytest.approx(1 - slip + slip / 4)
    for s2 in (1, 7, 3):
        assert P[4, 3, s2] == pytest.approx(slip / 4)
    # corner 0, action up: wall keeps it at 0; slip can also bump into the left wall
    assert P[0, 0, 0] == pytest.approx(1 - slip + 2 * slip / 4)
    assert np.allclose(P.sum(axis=2), 1.0)


def test_value_iteration_matches_exact_policy_evaluation():
    mdp = random_mdp(S=7, A=3)
    V, Q = value_iteration(mdp, mdp.true_reward)
    pi = greedy_policy(Q)
    assert np.allclose(policy_value(mdp, pi, mdp.true_reward), V, atol=1e-8)
    # no deterministic policy does better anywhere (brute force over all 3^7 policies is big; sample)
    rng = np.random.default_rng(0)
    for _ in range(50):
        other = np.eye(3)[rng.integers(3, size=7)]
        assert np.all(policy_value(mdp, other, mdp.true_reward) <= V + 1e-8)


def plain_value_iteration(P, R, gamma, tol):
    """S&B section 4.4, one state and one action at a time (lists, no numpy)."""
    S, A = len(R), len(R[0])
    v = [0.0] * S
    while True:
        new = [max(R[s][a] + gamma * sum(P[s][a][k] * v[k] for k in range(S)) for a in range(A)) for s in range(S)]
        delta = max(abs(new[s] - v[s]) for s in range(S))
        v = new
        if delta < tol:
            return np.array(v)


@pytest.mark.parametrize("reward_shape", ["S", "SA"])
def test_both_value_iterations_match_a_plain_loop(reward_shape):
    """The IRL caller (sparse lookahead, state or state-action reward) and the tabular caller (dense lookahead)
    of the one value iteration both reach the plain loop's V*."""
    mdp = random_mdp(S=7, A=3, seed=4)
    rng = np.random.default_rng(5)
    r = mdp.true_reward if reward_shape == "S" else rng.normal(size=(7, 3))
    R = np.repeat(r[:, None], 3, axis=1) if r.ndim == 1 else r
    v_ref = plain_value_iteration(mdp.P.tolist(), R.tolist(), mdp.discount, 1e-13)
    V, Q = value_iteration(mdp, r, tol=1e-13)
    assert np.allclose(V, v_ref, atol=1e-10) and np.allclose(Q.max(axis=1), V, atol=1e-10)
    res = dp.value_iteration(SimpleNamespace(P=mdp.P, R=R), dp.DPConfig(gamma=mdp.discount, tol=1e-13))
    assert np.allclose(res.v, v_ref, atol=1e-10)
    assert np.array_equal(res.policy, Q.argmax(axis=1))


def test_shared_value_iteration_trace_cap_and_callback():
    mdp = random_mdp(S=6, A=2, seed=1)
    seen = []

    def lookahead(v):
        return mdp.true_reward[:, None] + mdp.discount * np.einsum("sak,k->sa", mdp.P, v)

    res = bellman.value_iteration(lookahead, 6, tol=1e-9, max_iterations=10_000,
                                  on_iteration=lambda it, v: seen.append((it, v.copy())))
    assert res.converged and res.iterations == len(res.history) == len(seen) and res.history[-1] < 1e-9
    assert [it for it, _ in seen] == list(range(1, res.iterations + 1)) and np.array_equal(seen[-1][1], res.v)
    # each logged change is the sup-norm step between successive callbacks; contraction by gamma
    steps = [float(np.abs(b[1] - a[1]).max()) for a, b in zip(seen, seen[1:])]
    assert np.allclose(steps, res.history[1:]) and all(b <= mdp.discount * a + 1e-12 for a, b in zip(steps, steps[1:]))
    capped = bellman.value_iteration(lookahead, 6, tol=1e-9, max_iterations=3)
    assert not capped.converged and capped.iterations == 3 and np.array_equal(capped.v, seen[2][1])
    with pytest.raises(RuntimeError, match="did not reach tol"):
        dp.value_iteration(SimpleNamespace(P=mdp.P, R=np.repeat(mdp.true_reward[:, None], 2, 1)),
                           dp.DPConfig(gamma=mdp.discount, max_iterations=3))


def test_tabular_demonstrations_contract():
    d = TabularDemonstrations(states=np.zeros((3, 4), dtype=np.int32), actions=np.ones((3, 4), dtype=np.int64))
    assert d.states.dtype == np.int64 and (d.n, d.length) == (3, 4)
    with pytest.raises(ValueError, match=r"'states' \(3, 4\) and 'actions' \(3, 5\)"):
        TabularDemonstrations(states=np.zeros((3, 4), dtype=int), actions=np.zeros((3, 5), dtype=int))
    with pytest.raises(ValueError, match="'states' must hold integer indices"):
        TabularDemonstrations(states=np.zeros((3, 4)), actions=np.zeros((3, 4), dtype=int))


def test_state_occupancy_matches_power_series_loop():
    mdp = random_mdp(S=6, A=2)
    pi = np.full((6, 2), 0.5)
    d = state_occupancy(mdp, pi)
    P_pi = np.einsum("sa,sak->sk", pi, mdp.P)
    p, total = mdp.p0.copy(), np.zeros(6)
    for t in range(800):
        total += mdp.discount ** t * p
        p = p @ P_pi
    assert np.allclose(d, total, atol=1e-10)


def test_sampled_trajectories_follow_the_model():
    mdp = gridworld(GridworldSpec(size=4, slip=0.3, horizon=10))
    pi = expert_policy(mdp, mdp.true_reward)
    demos = sample_trajectories(mdp, pi, 4000, 10, np.random.default_rng(0))
    # the time-0 state distribution is p0, the time-1 one is p0 P_pi
    P_pi = np.einsum("sa,sak->sk", pi, mdp.P)
    for t, expected in ((0, mdp.p0), (1, mdp.p0 @ P_pi)):
        freq = np.bincount(demos.states[:, t], minlength=16) / 4000
        assert np.abs(freq - expected).max() < 0.025
    assert np.all(pi[demos.states, demos.actions] == 1.0)


def test_gridworld_bad_reward_cell_named():
    with pytest.raises(MDPError, match=r"reward_cells\[1\]"):
        gridworld(GridworldSpec(size=4, reward_cells=((0, 0, 1.0), (4, 0, 1.0))))


def test_objectworld_reward_matches_plain_definition():
    spec = ObjectworldSpec(size=8, n_objects=10, seed=3)
    mdp = objectworld(spec)
    cells, inner, outer = objectworld_layout(spec)
    assert mdp.n_actions == 5 and mdp.n_features == 4
    for s in range(64):
        r, c = divmod(s, 8)
        d = {0: np.inf, 1: np.inf}
        for cell, col in zip(cells, outer):
            orow, ocol = divmod(int(cell), 8)
            d[int(col)] = min(d[int(col)], float(np.hypot(r - orow, c - ocol)))
        expect = 1.0 if d[0] <= 3 and d[1] <= 2 else (-1.0 if d[0] <= 3 else 0.0)
        assert mdp.true_reward[s] == expect
    assert objectworld(spec).true_reward.tolist() == mdp.true_reward.tolist()  # seeded


def test_evd_zero_for_true_reward_and_positive_for_negated():
    mdp = gridworld(GridworldSpec(size=5, slip=0.1))
    assert expected_value_difference(mdp, mdp.true_reward, mdp.true_reward)["evd"] == pytest.approx(0, abs=1e-12)
    assert expected_value_difference(mdp, mdp.true_reward, -mdp.true_reward)["evd"] > 0.1


def test_empirical_svf_counts_visits():
    states = np.array([[0, 1, 1], [2, 2, 2]])
    assert np.allclose(empirical_svf(3, states), [0.5, 1.0, 1.5])
    assert np.allclose(empirical_svf(3, states, 0.5), [0.5, 0.375, 0.875])
