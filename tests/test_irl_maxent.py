"""MaxEnt IRL: gradient vs finite differences, passes vs plain loops and path enumeration, recovery."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from distirl.envs.gridworld import GridworldSpec, gridworld
from distirl.envs.tabular_mdp import MDPError, TabularMDP
from distirl.irl.maxent import (
    MaxEntConfig,
    MaxEntIRL,
    expected_svf_discounted,
    maxent_expert_counts,
    maxent_gradient,
    maxent_pass,
    soft_value_iteration_discounted,
    soft_value_iteration_finite,
)
from distirl.irl.maxent_reference import maxent_pass_loops
from distirl.irl.problem import IRLProblem
from distirl.irl.reward_metrics import expected_value_difference
from distirl.irl.tabular_demos import expert_policy, feature_counts, sample_trajectories
from distirl.types import TabularDemonstrations


def random_mdp(S=6, A=3, K=4, seed=0, horizon=7, deterministic=False) -> TabularMDP:
    rng = np.random.default_rng(seed)
    if deterministic:
        P = np.zeros((S, A, S))
        P[np.arange(S)[:, None], np.arange(A)[None, :], rng.integers(S, size=(S, A))] = 1.0
    else:
        P = rng.random((S, A, S)) ** 2
        P /= P.sum(axis=2, keepdims=True)
    p0 = rng.random(S)
    return TabularMDP(P=P, features=rng.normal(size=(S, K)), discount=0.8, horizon=horizon,
                      p0=p0 / p0.sum())


@pytest.mark.parametrize("variant", ["finite", "discounted"])
def test_gradient_matches_finite_differences(variant):
    mdp = random_mdp()
    rng = np.random.default_rng(1)
    theta = rng.normal(size=4)
    f_E = rng.normal(size=4)
    _, g = maxent_gradient(mdp, theta, f_E, variant=variant)
    h = 1e-5
    fd = np.zeros(4)
    for k in range(4):
        e = np.zeros(4)
        e[k] = h
        fd[k] = (maxent_gradient(mdp, theta + e, f_E, variant=variant)[0]
                 - maxent_gradient(mdp, theta - e, f_E, variant=variant)[0]) / (2 * h)
    assert np.max(np.abs(g - fd)) < 1e-5


def test_vectorised_pass_matches_plain_loop_reference():
    mdp = gridworld(GridworldSpec(size=5, slip=0.3))
    r = np.random.default_rng(2).normal(size=mdp.n_states)
    D, V, _ = maxent_pass(mdp, r, T=15)
    D_ref, V_ref = maxent_pass_loops(mdp.successors(), r.tolist(), mdp.p0.tolist(), 15)
    assert np.allclose(D, D_ref, atol=1e-12) and np.allclose(V, V_ref, atol=1e-12)
    assert D.sum() == pytest.approx(15.0)


def test_finite_pass_equals_path_enumeration_on_deterministic_mdp():
    """With deterministic dynamics, V_0(s) = log sum over paths exp(sum r) (Ziebart 2008, eq. 1)."""
    mdp = random_mdp(S=4, A=2, deterministic=True, horizon=4)
    r = np.random.default_rng(3).normal(size=4)
    D, V, _ = maxent_pass(mdp, r)
    nxt = mdp.P.argmax(axis=2)
    T = 4
    D_enum = np.zeros(4)
    for s0 in range(4):
        weights, visits = [], []
        for acts in itertools.product(range(2), repeat=T - 1):
            path = [s0]
            for a in acts:
                path.append(int(nxt[path[-1], a]))
            weights.append(math.exp(sum(r[s] for s in path)))
            visits.append(np.bincount(path, minlength=4))
        # T-th action is free (2 choices) and does not change the path's states
        Z = 2 * sum(weights)
        assert V[s0] == pytest.approx(math.log(Z), rel=1e-12)
        D_enum += mdp.p0[s0] * sum(2 * w * v for w, v in zip(weights, visits)) / Z
    assert np.allclose(D, D_enum, atol=1e-12)


def test_log_space_backward_pass_does_not_overflow():
    mdp = gridworld(GridworldSpec(size=4, slip=0.3))
    r = np.full(mdp.n_states, 50.0)
    pi, V = soft_value_iteration_finite(mdp, r, 1000)
    assert np.all(np.isfinite(V)) and np.allclose(pi, 0.25)
    assert V[0] == pytest.approx(1000 * 50 + 1000 * math.log(4), rel=1e-9)  # uniform soft choice


def test_discounted_svf_is_the_fixed_point_of_its_recursion():
    mdp = random_mdp(S=8, A=3)
    r = np.random.default_rng(4).normal(size=8)
    pi, V = soft_value_iteration_discounted(mdp, r)
    Q = r[:, None] + mdp.discount * np.einsum("sak,k->sa", mdp.P, V)
    assert np.allclose(V, np.log(np.exp(Q).sum(axis=1)), atol=1e-10)
    assert np.allclose(pi, np.exp(Q - V[:, None]), atol=1e-12)
    D = expected_svf_discounted(mdp, pi)
    D_loop = np.zeros(8)
    d = mdp.p0.copy()
    for _ in range(400):
        D_loop += d
        d = mdp.discount * np.einsum("s,sa,sak->k", d, pi, mdp.P)
    assert np.allclose(D, D_loop, atol=1e-10)


def test_maxent_recovers_a_reward_with_small_evd():
    mdp = gridworld(GridworldSpec(size=8, slip=0.3, horizon=16))
    pi = expert_policy(mdp, mdp.true_reward)
    demos = sample_trajectories(mdp, pi, 64, 16, np.random.default_rng(0))
    algo = MaxEntIRL(MaxEntConfig(iterations=150, lr=0.05, optimizer="adam", l2=1.0))
    res = algo.fit(IRLProblem(mdp=mdp, demos=demos))
    assert res.history[-1]["objective"] > res.history[0]["objective"]
    assert expected_value_difference(mdp, mdp.true_reward, res.reward)["evd_relative"] < 0.05
    # the learned reward ranks the goal highest
    assert int(np.argmax(res.reward)) == int(np.argmax(mdp.true_reward))


def test_problem_rejects_states_outside_the_grid_and_fit_needs_demos():
    mdp = gridworld(GridworldSpec(size=3))
    demos = TabularDemonstrations(states=np.array([[0, 1, 9]]), actions=np.zeros((1, 3), dtype=np.int64))
    with pytest.raises(MDPError, match=r"'states' index \(0, 2\): state 9"):
        IRLProblem(mdp=mdp, demos=demos)
    with pytest.raises(MDPError, match=r"MaxEnt IRL needs.*'demos'"):
        MaxEntIRL(MaxEntConfig(iterations=2)).fit(IRLProblem(mdp=mdp))


def test_expert_counts_are_discounted_only_in_the_discounted_variant():
    mdp = random_mdp()
    states = np.array([[0, 1, 2]])
    f = mdp.features
    assert np.allclose(maxent_expert_counts(mdp, states, "finite"), f[0] + f[1] + f[2])
    disc = maxent_expert_counts(mdp, states, "discounted")
    assert np.allclose(disc, f[0] + 0.8 * f[1] + 0.64 * f[2])
    assert np.allclose(feature_counts(f, states), f[0] + f[1] + f[2])
