"""TabularMDP validation, gridworld/objectworld generators and exact planning, against plain loops."""
from __future__ import annotations

import numpy as np
import pytest

from distirl.envs.gridworld import (GridworldSpec, ObjectworldSpec, grid_transitions, gridworld,
                                    objectworld, objectworld_layout)
from distirl.envs.tabular_mdp import MDPError, TabularMDP, validate_trajectories
from distirl.irl.demos import empirical_svf, expert_policy, sample_trajectories
from distirl.irl.solve import (expected_value_difference, greedy_policy, policy_value,
                               state_occupancy, value_iteration)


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
