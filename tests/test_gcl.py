"""Guided cost learning: the importance-sampled partition function, the discriminator form, the sampled soft
Q-iteration, config errors, and a small learning run of the ``gcl`` job checked against exact MaxEnt."""
from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from distirl.cli import main as launch
from distirl.config import ConfigError
from distirl.envs.gridworld import GridworldSpec, gridworld
from distirl.envs.tabular_mdp import MDPError, TabularMDP
from distirl.irl.gcl import (
    GCLConfig,
    gcl_discriminator,
    gcl_discriminator_loss,
    gcl_reward_loss,
    log_partition_estimate,
    mixture_log_density,
    trajectory_log_prob,
)
from distirl.irl.maxent import soft_value_iteration_finite
from distirl.irl.reward_metrics import expected_value_difference, reward_correlation
from distirl.irl.sampled_soft_q import TransitionBuffer, soft_q_iteration
from distirl.irl.tabular_demos import sample_trajectories
from distirl.jobs.training import resolve_config

REPO = Path(__file__).resolve().parent.parent


def _tiny_mdp(S: int = 3, A: int = 2, T: int = 3, seed: int = 0) -> tuple[TabularMDP, np.ndarray]:
    rng = np.random.default_rng(seed)
    P = rng.dirichlet(np.ones(S), size=(S, A))
    mdp = TabularMDP(P=P, features=np.eye(S), discount=0.9, horizon=T, p0=np.full(S, 1.0 / S))
    return mdp, rng.normal(size=S)


def _random_policy(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return rng.dirichlet(np.ones(shape[-1]), size=shape[:-1])


def _enumerated_log_z(mdp: TabularMDP, r: np.ndarray, s0: int, T: int) -> float:
    """``log sum_tau p(tau | s_0) exp(R(tau))`` over every action and next-state sequence from ``s0``."""
    S, A = mdp.n_states, mdp.n_actions
    total = 0.0
    for path in itertools.product(range(A), range(S), repeat=T - 1):
        s, p, R = s0, 1.0, r[s0]
        for a, s_next in zip(path[0::2], path[1::2]):
            p *= mdp.P[s, a, s_next]
            s = s_next
            R += r[s]
        total += p * math.exp(R)
    return math.log(total)


def test_log_partition_estimate_matches_a_plain_loop_and_survives_large_rewards():
    rng = np.random.default_rng(0)
    R, log_q = rng.normal(size=50) * 3, rng.normal(size=50) * 2 - 5
    loop = sum(math.exp(R[j]) / math.exp(log_q[j]) for j in range(50)) / 50
    got = log_partition_estimate(torch.as_tensor(R), torch.as_tensor(log_q))
    assert float(got) == pytest.approx(math.log(loop), rel=1e-12)
    big = log_partition_estimate(torch.as_tensor(R + 2000.0), torch.as_tensor(log_q))   # exp(2000) overflows
    assert float(big) == pytest.approx(float(got) + 2000.0, rel=1e-12)
    grouped = log_partition_estimate(torch.as_tensor(np.stack([R, R[::-1]])), torch.as_tensor(np.stack([log_q] * 2)))
    assert float(grouped[0]) == pytest.approx(float(got), rel=1e-12)
    # the reward loss: minus the demonstrations' mean return plus the mean log Z of the groups
    R_demo = torch.as_tensor(rng.normal(size=2))
    loss = gcl_reward_loss(R_demo, torch.as_tensor(np.stack([R, R[::-1]])), torch.as_tensor(np.stack([log_q] * 2)))
    assert float(loss) == pytest.approx(-float(R_demo.mean()) + float(grouped.mean()), rel=1e-12)


def test_mixture_density_and_trajectory_log_prob_match_plain_loops():
    rng = np.random.default_rng(1)
    S, A, T, M = 4, 3, 5, 7
    pi_t, pi = _random_policy(rng, (T, S, A)), _random_policy(rng, (S, A))
    states, actions = rng.integers(S, size=(M, T)), rng.integers(A, size=(M, T))
    lp_t, lp = trajectory_log_prob(np.log(pi_t), states, actions), trajectory_log_prob(np.log(pi), states, actions)
    for m in range(M):
        ref_t = sum(math.log(pi_t[t, states[m, t], actions[m, t]]) for t in range(T - 1))
        ref = sum(math.log(pi[states[m, t], actions[m, t]]) for t in range(T - 1))
        assert lp_t[m] == pytest.approx(ref_t) and lp[m] == pytest.approx(ref)
    mix = mixture_log_density(np.stack([lp_t, lp]), [3, 1])
    assert np.allclose(np.exp(mix), 0.75 * np.exp(lp_t) + 0.25 * np.exp(lp))


def test_importance_sampled_z_from_a_mixture_matches_the_enumerated_partition_function():
    mdp, r = _tiny_mdp()
    T, n = 3, 40_000
    rng = np.random.default_rng(2)
    pi_a, pi_b = _random_policy(rng, (T, 3, 2)), _random_policy(rng, (3, 2))   # "policy" and "demonstrations"
    for s0 in range(3):
        a = sample_trajectories(mdp, pi_a, n, T, rng, start=np.full(n, s0))
        b = sample_trajectories(mdp, pi_b, n // 4, T, rng, start=np.full(n // 4, s0))
        states, actions = np.concatenate([a.states, b.states]), np.concatenate([a.actions, b.actions])
        assert np.all(states[:, 0] == s0)
        comps = np.stack([trajectory_log_prob(np.log(pi_a), states, actions),
                          trajectory_log_prob(np.log(pi_b), states, actions)])
        log_q = mixture_log_density(comps, [n, n // 4])
        est = float(log_partition_estimate(torch.as_tensor(r[states].sum(axis=1)), torch.as_tensor(log_q)))
        assert est == pytest.approx(_enumerated_log_z(mdp, r, s0, T), abs=0.02)


def test_discriminator_matches_its_closed_form_and_loss():
    rng = np.random.default_rng(3)
    R, log_q, log_Z = rng.normal(size=20), rng.normal(size=20), 0.7
    Z, q = math.exp(log_Z), np.exp(log_q)
    closed = (np.exp(R) / Z) / (np.exp(R) / Z + q)
    D = gcl_discriminator(torch.as_tensor(R), torch.as_tensor(log_q), log_Z).numpy()
    assert np.allclose(D, closed, rtol=1e-12)
    t = [torch.as_tensor(x) for x in (R[:8], log_q[:8], R[8:], log_q[8:])]
    loss = float(gcl_discriminator_loss(*t, log_Z))
    assert loss == pytest.approx(-np.log(closed[:8]).mean() - np.log(1 - closed[8:]).mean(), rel=1e-12)


def test_soft_q_iteration_on_many_sampled_transitions_approaches_the_exact_soft_policy():
    mdp, r = _tiny_mdp(S=4, A=3, T=6, seed=4)
    rng = np.random.default_rng(4)
    buffer = TransitionBuffer(n_states=4, n_actions=3, capacity=400_000)
    demos = sample_trajectories(mdp, np.full((4, 3), 1 / 3), 20_000, 11, rng)
    assert buffer.add(demos.states, demos.actions) == 200_000 == len(buffer)
    Q, pi = soft_q_iteration(r, *buffer.arrays(), n_actions=3, horizon=6)
    pi_exact, _ = soft_value_iteration_finite(mdp, r, 6)
    assert np.abs(pi - pi_exact).max() < 0.01 and np.allclose(pi.sum(axis=-1), 1.0)
    half, _ = soft_q_iteration(r, *buffer.arrays(), n_actions=3, horizon=6, Q_prev=np.zeros_like(Q), step=0.5)
    assert not np.allclose(half, pi)


def test_transition_buffer_keeps_the_newest_transitions():
    buffer = TransitionBuffer(n_states=10, n_actions=2, capacity=5)
    buffer.add(np.array([[0, 1, 2, 3]]), np.array([[1, 0, 1, 0]]))
    buffer.add(np.array([[4, 5, 6]]), np.array([[0, 1, 0]]))
    sa, nxt = buffer.arrays()
    assert len(buffer) == 5 and sorted(nxt.tolist()) == [1, 2, 3, 5, 6]
    assert sorted(sa.tolist()) == sorted([0 * 2 + 1, 1 * 2 + 0, 2 * 2 + 1, 4 * 2 + 0, 5 * 2 + 1])
    assert buffer.add(np.array([[7, 8, 9]]), np.array([[1, 1, 1]])) == 2      # drops the two oldest
    assert len(buffer) == 5 and sorted(buffer.arrays()[1].tolist()) == [3, 5, 6, 8, 9]


def test_sampled_trajectories_follow_time_indexed_policies_and_given_starts():
    mdp = gridworld(GridworldSpec(size=4, slip=0.0, horizon=3))
    pi = np.zeros((3, 16, 4))
    pi[0, :, 1] = pi[1, :, 3] = pi[2, :, 0] = 1.0          # down, then right, then up
    demos = sample_trajectories(mdp, pi, 5, 3, np.random.default_rng(0), start=np.zeros(5, dtype=int))
    assert demos.states.tolist() == [[0, 4, 5]] * 5 and demos.actions.tolist() == [[1, 3, 0]] * 5
    with pytest.raises(MDPError, match="'start'"):
        sample_trajectories(mdp, pi, 2, 3, np.random.default_rng(0), start=np.array([0, 99]))
    with pytest.raises(MDPError, match="'pi'"):
        sample_trajectories(mdp, pi[:2], 2, 3, np.random.default_rng(0))


@pytest.mark.parametrize("kwargs,key", [({"samples_per_demo": 0}, "gcl.samples_per_demo"), ({"lr": 0.0}, "gcl.lr"),
                                        ({"policy_step": 1.5}, "gcl.policy_step"), ({"hidden": (8, 0)}, "gcl.hidden"),
                                        ({"demo_smoothing": 0.0}, "gcl.demo_smoothing"), ({"l2": -1.0}, "gcl.l2")])
def test_config_errors_name_the_key(kwargs, key):
    with pytest.raises(ConfigError, match=key):
        GCLConfig(**kwargs)


@pytest.mark.parametrize("sets,key", [(["gcl.history=0"], "gcl.history"), (["gcl.bogus=1"], "gcl.bogus"),
                                      (["gcl.objective=gan"], "gcl.objective"), (["env.kind=mountaincar"], "env.kind")])
def test_config_file_errors_name_the_key(sets, key):
    with pytest.raises(ConfigError, match=key):
        resolve_config(REPO / "configs" / "irl_gcl_gridworld.yaml", sets)


@pytest.mark.parametrize("objective", ["likelihood", "discriminator"])
def test_gcl_job_learns_a_reward_close_to_exact_maxent(tmp_path, objective):
    # 8x8, 16 steps, 32 demonstrations, 60 rounds: seeds 0-4 (likelihood) and 0-2 (discriminator) measured
    # evd_ratio <= 0.0012 (MaxEnt on the same demonstrations <= 0.0013) and a correlation with MaxEnt's reward of
    # 0.944-0.983; a zero reward loses ~100 % of the optimal value.
    argv = ["--config", str(REPO / "configs" / "irl_gcl_gridworld.yaml"), "--out", str(tmp_path), "--no-progress"]
    for s in ("env.size=8", "env.horizon=16", "demos.n_demos=32", "gcl.iterations=60", f"gcl.objective={objective}"):
        argv += ["--set", s]
    assert launch(argv) == 0
    folder = next(p for p in tmp_path.iterdir() if (p / "summary.json").exists())
    summary = json.loads((folder / "summary.json").read_text())
    mdp = TabularMDP.load(str(folder / "mdp.npz"))
    reward, ref = np.load(folder / "reward.npy"), np.load(folder / "maxent_reward.npy")
    again = expected_value_difference(mdp, mdp.true_reward, reward)
    assert again["evd_relative"] == pytest.approx(summary["evd_ratio"], abs=1e-12)
    assert expected_value_difference(mdp, mdp.true_reward, ref)["evd_relative"] == pytest.approx(
        summary["maxent_evd_ratio"], abs=1e-12)
    assert summary["evd_ratio"] < 0.02 and summary["maxent_evd_ratio"] < 0.02
    assert reward_correlation(ref, reward) == pytest.approx(summary["reward_correlation_with_maxent"])
    assert summary["reward_correlation_with_maxent"] > 0.85
    assert summary["env_steps"] == 60 * 32 * 16 * 15 and summary["status"] == "completed"
