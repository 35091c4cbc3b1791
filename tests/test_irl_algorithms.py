"""APP, linear IRL, MMP and deep MaxEnt: solver results, closed-form pieces and recovery on small grids."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from distirl.config import ConfigError
from distirl.envs.gridworld import GridworldSpec, ObjectworldSpec, gridworld, objectworld
from distirl.envs.tabular_mdp import MDPError
from distirl.irl.app import (
    APPConfig,
    ApprenticeshipLearning,
    apprenticeship_loop,
    max_margin_qp,
    mixture_weights,
    projection_step,
)
from distirl.irl.deep_maxent import DeepMaxEntConfig, DeepMaxEntIRL, init_reward_net
from distirl.irl.exact_mdp import (
    expected_value,
    feature_expectations,
    optimal_policy,
    policy_value,
    state_action_occupancy,
)
from distirl.irl.linear import LinearIRL, LinearIRLConfig, ng_russell_margins
from distirl.irl.maxent import maxent_objective_and_svf
from distirl.irl.mmp import MaximumMarginPlanning, MMPConfig, loss_augmented_plan, mmp_loss
from distirl.irl.problem import IRLProblem
from distirl.irl.registry import IRL_ALGORITHMS, make_irl
from distirl.irl.result import IRLResult
from distirl.irl.reward_metrics import expected_value_difference, reward_correlation
from distirl.irl.tabular_demos import empirical_sa_visitation, expert_policy, sample_trajectories

torch.set_num_threads(1)


def expert_problem(mdp):
    """The problem with the expert's (optimal) policy known: APP then matches the exact mu_E."""
    return IRLProblem(mdp=mdp, expert_policy=expert_policy(mdp, mdp.true_reward))


def test_projection_step_is_the_orthogonal_projection():
    rng = np.random.default_rng(0)
    mu_E, a, b = rng.normal(size=(3, 5))
    p = projection_step(mu_E, a, b)
    assert abs((mu_E - p) @ (b - a)) < 1e-12  # residual orthogonal to the line
    assert np.allclose(np.cross((p - a)[:3], (b - a)[:3]), 0, atol=1e-12)  # p on the line


def test_max_margin_qp_closed_form_two_points():
    """One learner: the best unit w points along mu_E - mu_0 and t = ||mu_E - mu_0||."""
    mu_E, mu0 = np.array([1.0, 2.0, 0.5]), np.array([0.0, 0.0, 0.5])
    res = max_margin_qp(mu_E, [mu0])
    assert res.ok and res.extra["t"] == pytest.approx(np.sqrt(5), rel=1e-5)
    assert np.allclose(res.x, (mu_E - mu0) / np.sqrt(5), atol=1e-5)


def test_seed_svm_form_infeasible_is_a_result_with_constraints():
    mu_E = np.array([0.5, 0.5])
    res = max_margin_qp(mu_E, [np.array([0.0, 0.0]), np.array([1.0, 1.0])], form="svm")
    assert not res.ok and res.status == "infeasible"
    assert len(res.constraints) == 2 and "mu_1" in res.constraints[1]


def test_app_svm_infeasibility_stops_or_drops_explicitly():
    mdp = objectworld(ObjectworldSpec(size=6, n_objects=6, seed=1))
    problem = expert_problem(mdp)
    stop = ApprenticeshipLearning(APPConfig(method="max_margin", qp="svm", max_iterations=30)).fit(problem)
    drop = ApprenticeshipLearning(APPConfig(method="max_margin", qp="svm", max_iterations=30,
                                            on_infeasible="drop_oldest")).fit(problem)
    if stop.status == "infeasible":
        assert "constraints" in stop.history[-1]
        assert any(h.get("event") == "dropped_oldest" for h in drop.history)
    else:  # never infeasible in 30 steps: both must then agree
        assert stop.status == drop.status


@pytest.mark.parametrize("method", ["max_margin", "projection"])
def test_app_matches_expert_feature_expectations(method):
    mdp = objectworld(ObjectworldSpec(size=8, n_objects=8, seed=0))
    mu_E = feature_expectations(mdp, expert_policy(mdp, mdp.true_reward))
    res = ApprenticeshipLearning(APPConfig(method=method, max_iterations=50, epsilon=1e-3, patience=0)).fit(
        expert_problem(mdp))
    mus = np.stack(res.info["mus"], 1)
    # the reported mixture really reproduces mu_E to the reported error, recomputed here
    lam = res.info["mixture_weights"]
    assert lam.min() > -1e-6 and lam.sum() == pytest.approx(1, abs=1e-6)
    assert np.linalg.norm(mu_E - mus @ lam) == pytest.approx(res.info["feature_match_error"], abs=1e-6)
    assert res.info["feature_match_error"] < 1e-2
    first_gap = np.linalg.norm(mu_E - res.info["mus"][0])
    assert res.info["feature_match_error"] < 0.01 * first_gap
    # the selected policy is the learner whose mu is closest to mu_E, and the reward is phi @ w
    closest = min(range(len(res.info["mus"])), key=lambda j: np.linalg.norm(mu_E - res.info["mus"][j]))
    assert np.array_equal(res.policy, res.info["policies"][closest])
    assert np.allclose(res.reward, mdp.features @ res.weights)
    assert res.summary["feature_match_error"] == res.info["feature_match_error"]


def test_app_from_demonstrations_matches_their_feature_counts():
    """Without the expert's policy, mu_E is the demonstrations' discounted feature counts over their length."""
    from distirl.irl.tabular_demos import feature_counts

    mdp = objectworld(ObjectworldSpec(size=6, n_objects=6, seed=0, horizon=12))
    demos = sample_trajectories(mdp, expert_policy(mdp, mdp.true_reward), 32, 12, np.random.default_rng(0))
    res = ApprenticeshipLearning(APPConfig(method="max_margin", max_iterations=30)).fit(
        IRLProblem(mdp=mdp, demos=demos))
    mu_E = feature_counts(mdp.features, demos.states, mdp.discount)
    mus = np.stack(res.info["mus"], 1)
    assert np.allclose(mus[:, 0], feature_expectations(mdp, res.info["policies"][0], horizon=12))
    assert np.linalg.norm(mu_E - mus @ res.info["mixture_weights"]) < 0.05 * np.linalg.norm(mu_E - mus[:, 0])


def test_mixture_weights_recover_a_known_mixture():
    rng = np.random.default_rng(1)
    mus = [rng.normal(size=4) for _ in range(3)]
    target = 0.2 * mus[0] + 0.8 * mus[2]
    res = mixture_weights(target, mus)
    assert res.ok and np.allclose(res.x, [0.2, 0.0, 0.8], atol=1e-4)


def test_ng_russell_margins_are_nonnegative_for_the_true_reward():
    mdp = gridworld(GridworldSpec(size=4, slip=0.2))
    a1 = optimal_policy(mdp, mdp.true_reward).argmax(1)
    G, owner = ng_russell_margins(mdp, a1)
    assert G.shape == (16 * 3, 16) and np.all(G @ mdp.true_reward >= -1e-10)
    # row for (s, a): V^{a then pi}(s) - V^pi(s) up to gamma, checked by exact policy evaluation
    s, a = 5, int((a1[5] + 1) % 4)
    pi = np.eye(4)[a1]
    V = policy_value(mdp, pi, mdp.true_reward)
    q_a = mdp.true_reward[s] + mdp.discount * mdp.P[s, a] @ V
    row = G[(owner == s)][[b for b in range(4) if b != a1[s]].index(a)]
    assert mdp.discount * (row @ mdp.true_reward) == pytest.approx(V[s] - q_a, abs=1e-9)


def test_linear_irl_recovers_goal_and_policy():
    mdp = gridworld(GridworldSpec(size=5, slip=0.1))
    problem = IRLProblem(mdp=mdp, expert_policy=optimal_policy(mdp, mdp.true_reward))
    res = LinearIRL(LinearIRLConfig(l1=0.5)).fit(problem)
    assert res.status == "ok"
    assert int(np.argmax(res.reward)) == int(np.argmax(mdp.true_reward))
    assert expected_value_difference(mdp, mdp.true_reward, res.reward)["evd_relative"] < 0.01


def test_linear_irl_bad_policy_is_an_error():
    mdp = gridworld(GridworldSpec(size=3))
    with pytest.raises(MDPError, match="'policy'"):
        ng_russell_margins(mdp, np.full(9, 7))
    with pytest.raises(MDPError, match=r"'expert_policy'.*\(9, 4\)"):
        IRLProblem(mdp=mdp, expert_policy=np.full(9, 7))
    with pytest.raises(MDPError, match=r"linear IRL needs.*'expert_policy'"):
        LinearIRL(LinearIRLConfig()).fit(IRLProblem(mdp=mdp))


def test_loss_augmented_plan_beats_every_sampled_policy():
    mdp = gridworld(GridworldSpec(size=4, slip=0.2))
    rng = np.random.default_rng(0)
    r, loss = rng.normal(size=16), rng.random((16, 4))
    mu = loss_augmented_plan(mdp, r, loss, None, mdp.p0)
    best = (r[:, None] + loss).ravel() @ mu.ravel()
    for _ in range(30):
        pi = np.eye(4)[rng.integers(4, size=16)]
        other = state_action_occupancy(mdp, pi)
        assert (r[:, None] + loss).ravel() @ other.ravel() <= best + 1e-9


def test_mmp_loss_zero_on_expert_actions():
    mu_E = np.array([[2.0, 0.0], [0.0, 0.0], [1.0, 1.0]])
    assert np.allclose(mmp_loss(3, 2, mu_E, 1.0), [[0, 1], [0, 0], [0.5, 0.5]])


def test_mmp_recovers_a_useful_reward():
    mdp = gridworld(GridworldSpec(size=8, slip=0.3, horizon=16))
    pi = expert_policy(mdp, mdp.true_reward)
    demos = sample_trajectories(mdp, pi, 64, 16, np.random.default_rng(0))
    res = MaximumMarginPlanning(MMPConfig(iterations=60, lr=0.3)).fit(IRLProblem(mdp=mdp, demos=demos))
    assert res.history[-1]["objective"] < res.history[0]["objective"]
    assert expected_value_difference(mdp, mdp.true_reward, res.reward)["evd_relative"] < 0.05
    assert empirical_sa_visitation(64, 4, demos, mdp.discount).sum() == pytest.approx(
        sum(mdp.discount ** t for t in range(16)))


def test_deep_maxent_backprop_matches_the_maxent_gradient():
    """The MLP's parameter gradient equals J^T (svf_E - D - l2 r), J checked by autograd per state."""
    mdp = objectworld(ObjectworldSpec(size=5, n_objects=5, seed=2, horizon=6))
    demos = sample_trajectories(mdp, expert_policy(mdp, mdp.true_reward), 8, 6, np.random.default_rng(0))
    net = init_reward_net(mdp.n_features, DeepMaxEntConfig(hidden=(8,), iterations=1, reward_l2=0.0))
    r = net(torch.as_tensor(mdp.features)).squeeze(-1)
    svf_E = np.bincount(demos.states.ravel(), minlength=25) / 8
    _, g_r = maxent_objective_and_svf(mdp, r.detach().numpy(), svf_E, T=6)
    params = list(net.parameters())
    grads = torch.autograd.grad(r, params, grad_outputs=torch.as_tensor(g_r), retain_graph=True)
    w0 = params[-1]
    manual = sum(g_r[s] * torch.autograd.grad(r[s], w0, retain_graph=True)[0] for s in range(25))
    assert torch.allclose(grads[-1], manual, atol=1e-12)


def test_deep_maxent_recovers_objectworld_reward_better_than_chance():
    mdp = objectworld(ObjectworldSpec(size=8, n_objects=10, seed=0, horizon=16))
    demos = sample_trajectories(mdp, expert_policy(mdp, mdp.true_reward), 64, 16, np.random.default_rng(0))
    res = DeepMaxEntIRL(DeepMaxEntConfig(iterations=200, lr=1e-2, reward_l2=0.0)).fit(IRLProblem(mdp=mdp, demos=demos))
    assert res.history[-1]["objective"] > res.history[0]["objective"]
    assert reward_correlation(mdp.true_reward, res.reward) > 0.3
    random_evd = expected_value_difference(mdp, mdp.true_reward, np.random.default_rng(1).normal(size=64))
    assert expected_value_difference(mdp, mdp.true_reward, res.reward)["evd"] < 0.5 * random_evd["evd"]


def test_app_stops_as_stalled_when_the_rl_step_repeats_itself():
    mdp = objectworld(ObjectworldSpec(size=5, n_objects=5, seed=0))
    mu_E = feature_expectations(mdp, expert_policy(mdp, mdp.true_reward))
    fixed = np.eye(5)[np.full(25, 4)]  # always stay: never the expert (ties break to action 0)
    res = apprenticeship_loop(APPConfig(method="max_margin", patience=3, max_iterations=40), mu_E, mdp.features,
                              rl_step=lambda w: fixed, mu_of=lambda pi: feature_expectations(mdp, pi),
                              initial_policy=lambda rng: fixed)
    assert res.status == "stalled" and res.info["rl_steps"] <= 5


@pytest.mark.parametrize("name", sorted(IRL_ALGORITHMS))
def test_every_registered_algorithm_fits_a_problem_from_its_default_config(name):
    """One interface: cls(cfg).fit(problem) -> IRLResult with a finite (S,) reward; the policy it yields (its own
    pick where it makes one, else the reward's optimal policy) loses less than half of a random reward's loss."""
    mdp = gridworld(GridworldSpec(size=5, slip=0.1, horizon=10))
    pi = expert_policy(mdp, mdp.true_reward)
    problem = IRLProblem(mdp=mdp, demos=sample_trajectories(mdp, pi, 32, 10, np.random.default_rng(0)),
                         expert_policy=pi)
    algorithm = make_irl(name, IRL_ALGORITHMS[name].config_cls())
    res = algorithm.fit(problem)
    assert isinstance(res, IRLResult) and res.reward.shape == (25,) and np.all(np.isfinite(res.reward))

    def loss(policy):
        return expected_value(mdp, pi, mdp.true_reward) - expected_value(mdp, policy, mdp.true_reward)

    learned = res.policy if res.policy is not None else optimal_policy(mdp, res.reward)
    assert loss(learned) < 0.5 * loss(optimal_policy(mdp, np.random.default_rng(1).normal(size=25)))
    # the algorithm keeps no state between fits: a second fit gives the same reward
    assert np.array_equal(algorithm.fit(problem).reward, res.reward)


def test_registry_names_the_known_algorithms_and_the_config_type():
    with pytest.raises(ConfigError, match=r"unknown IRL algorithm 'maxnet'.*'maxent'"):
        make_irl("maxnet", MMPConfig())
    with pytest.raises(TypeError, match="'mmp' takes a MMPConfig, got LinearIRLConfig"):
        make_irl("mmp", LinearIRLConfig())
