"""Tabular methods: exact evaluation, PI/VI, the fast learner loops against plain dict loops,
learning targets through launch.py, and bad input."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from distirl.cli import main
from distirl.config import REPO_ROOT, ConfigError
from distirl.envs.easy21 import dealer_final_distribution, easy21_model
from distirl.jobs.training import resolve_config
from distirl.tabular.dp import DPConfig, policy_iteration, value_iteration
from distirl.tabular.exact import policy_evaluation, score_policy
from distirl.tabular.mc import MonteCarloConfig, MonteCarloControl
from distirl.tabular.qlearning import QLearning, QLearningConfig
from distirl.tabular.sampling import Easy21Deals, dealer_play
from distirl.tabular.sarsa import SarsaLambda, SarsaLambdaConfig

CONFIGS = REPO_ROOT / "configs"


@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_policy_evaluation_matches_iterative_sweeps(gamma):
    m = easy21_model(17)
    rng = np.random.default_rng(0)
    pi = rng.random((210, 2))
    pi /= pi.sum(1, keepdims=True)
    v = np.zeros(210)
    for _ in range(5000):  # plain iterative policy evaluation (S&B 4.1), one state at a time
        new = np.zeros(210)
        for s in range(210):
            for a in range(2):
                new[s] += pi[s, a] * (m.R[s, a] + gamma * m.P[s, a] @ v)
        if np.abs(new - v).max() < 1e-14:
            v = new
            break
        v = new
    np.testing.assert_allclose(policy_evaluation(m.P, m.R, pi, gamma), v, atol=1e-11)
    np.testing.assert_allclose(policy_evaluation(m.P, m.R, pi, gamma, 21), v, atol=1e-11)


@pytest.mark.parametrize("stick,gamma", [(17, 1.0), (16, 1.0), (17, 0.8)])
def test_policy_and_value_iteration_reach_the_optimum(stick, gamma):
    m = easy21_model(stick)
    pi = policy_iteration(m, DPConfig(gamma=gamma))
    vi = value_iteration(m, DPConfig(gamma=gamma, tol=1e-13))
    assert np.abs(pi.v - vi.v).max() < 1e-9
    # no single-state deviation improves the PI policy: it is optimal
    assert np.all(pi.q.max(axis=1) <= pi.v + 1e-12)
    if gamma == 1.0:
        assert abs(score_policy(m, vi.policy).expected_return - score_policy(m, pi.policy).expected_return) < 1e-9


def test_vectorised_dealer_play_matches_exact_distribution():
    rng = np.random.default_rng(1)
    n = 100_000
    for first in (2, 9):
        final = dealer_play(np.full(n, first), 17, rng)
        counts = np.bincount(final, minlength=22)
        p = dealer_final_distribution(17)[first - 1]
        sd = np.sqrt(p * (1 - p) / n)
        assert np.all(np.abs(counts / n - p) <= 5 * sd + 1e-12)


def _choose(Q, s, u, coin, eps):
    return coin if u < eps else (0 if Q[s][0] >= Q[s][1] else 1)


def _epsilon(cfg, N, s):
    return cfg.epsilon if cfg.epsilon_schedule == "constant" else cfg.epsilon_n0 / (cfg.epsilon_n0 + sum(N[s]))


def _reference_episodes(cfg, n_episodes, seed, kind):
    """Plain dict-keyed loops consuming the same pre-drawn randomness as the fast learners.

    Q-learning updates after every step; Monte Carlo after the episode, newest visit first, with
    ``N(s, a)`` counted at the update (so exploration sees counts from finished episodes).
    """
    deals = Easy21Deals(dealer_stick=17, seed=seed)
    u, coin, card = deals.steps()
    dealer, player, final = deals.starts(n_episodes)
    Q = {(d, p): [0.0, 0.0] for d in range(1, 11) for p in range(1, 22)}
    N = {k: [0, 0] for k in Q}
    j = 0
    for e in range(n_episodes):
        s = (dealer[e], player[e])
        trace = []
        while True:
            a = _choose(Q, s, u[j], coin[j], _epsilon(cfg, N, s))
            c = card[j]
            j += 1
            if a == 1:
                f = final[e]
                r = 1 if f == 0 or f < s[1] else (0 if f == s[1] else -1)
                nxt = None
            else:
                nxt = (s[0], s[1] + c) if 1 <= s[1] + c <= 21 else None
                r = 0 if nxt else -1
            trace.append((s, a))
            if kind == "q":
                N[s][a] += 1
                alpha = N[s][a] ** -cfg.alpha_power if cfg.alpha_schedule == "visits" else cfg.alpha
                target = r + (cfg.gamma * max(Q[nxt]) if nxt else 0.0)
                Q[s][a] += alpha * (target - Q[s][a])
            if nxt is None:
                break
            s = nxt
        if kind == "mc":
            g = float(r)
            for s_t, a_t in reversed(trace):
                N[s_t][a_t] += 1
                Q[s_t][a_t] += (g - Q[s_t][a_t]) / N[s_t][a_t]
                g *= cfg.gamma
    return Q


def _table(Q):
    return np.array([Q[(d, p)] for d in range(1, 11) for p in range(1, 22)])


@pytest.mark.parametrize("cfg", [
    QLearningConfig(gamma=0.9, alpha=0.1, epsilon=0.3),
    QLearningConfig(alpha_schedule="visits", alpha_power=0.8, epsilon_schedule="visits", epsilon_n0=50),
])
def test_qlearning_loop_matches_a_plain_dict_loop(cfg):
    fast = QLearning(cfg, dealer_stick=17, seed=5)
    fast.train(3000)
    np.testing.assert_allclose(fast.q_table(), _table(_reference_episodes(cfg, 3000, 5, "q")), atol=1e-12)


@pytest.mark.parametrize("cfg", [MonteCarloConfig(gamma=0.8, epsilon_schedule="constant", epsilon=0.2),
                                 MonteCarloConfig(epsilon_n0=20)])
def test_mc_loop_matches_a_plain_dict_loop(cfg):
    fast = MonteCarloControl(cfg, dealer_stick=17, seed=9)
    fast.train(3000)
    np.testing.assert_allclose(fast.q_table(), _table(_reference_episodes(cfg, 3000, 9, "mc")), atol=1e-12)


def _reference_sarsa(cfg, n_episodes, seed):
    """Textbook SARSA(lambda) with a dense trace table over every (s, a) (S&B section 12.7)."""
    deals = Easy21Deals(dealer_stick=17, seed=seed)
    u, coin, card = deals.steps()
    dealer, player, final = deals.starts(n_episodes)
    Q = {(d, p): [0.0, 0.0] for d in range(1, 11) for p in range(1, 22)}
    N = {k: [0, 0] for k in Q}
    j = 0
    for e in range(n_episodes):
        E = {k: [0.0, 0.0] for k in Q}
        s = (dealer[e], player[e])
        a = _choose(Q, s, u[j], coin[j], _epsilon(cfg, N, s))
        j += 1
        while True:
            N[s][a] += 1
            E[s][a] = 1.0 if cfg.trace == "replacing" else E[s][a] + 1.0
            nxt = None
            if a == 1:
                f = final[e]
                delta = (1 if f == 0 or f < s[1] else (0 if f == s[1] else -1)) - Q[s][1]
            elif not 1 <= s[1] + card[j] <= 21:
                delta = -1 - Q[s][0]
                j += 1
            else:
                nxt = (s[0], s[1] + card[j])
                a2 = _choose(Q, nxt, u[j], coin[j], _epsilon(cfg, N, nxt))
                j += 1
                delta = cfg.gamma * Q[nxt][a2] - Q[s][a]
            for k in Q:
                for b in (0, 1):
                    if E[k][b]:
                        alpha = N[k][b] ** -cfg.alpha_power if cfg.alpha_schedule == "visits" else cfg.alpha
                        Q[k][b] += alpha * delta * E[k][b]
                        E[k][b] *= cfg.gamma * cfg.lam
            if nxt is None:
                break
            s, a = nxt, a2
    return Q


@pytest.mark.parametrize("cfg", [
    SarsaLambdaConfig(gamma=0.9, lam=0.7, alpha_schedule="constant", alpha=0.1, epsilon_schedule="constant",
                      epsilon=0.2),
    SarsaLambdaConfig(lam=0.9, trace="replacing", epsilon_n0=30),
])
def test_sarsa_lambda_loop_matches_dense_trace_reference(cfg):
    fast = SarsaLambda(cfg, dealer_stick=17, seed=4)
    fast.train(1500)
    np.testing.assert_allclose(fast.q_table(), _table(_reference_sarsa(cfg, 1500, 4)), atol=1e-12)


def test_sarsa_lambda_learns():
    cfg = SarsaLambdaConfig(lam=0.5, alpha_power=0.8, epsilon_schedule="constant", epsilon=0.1)
    agent = SarsaLambda(cfg, dealer_stick=17, seed=2)
    agent.train(300_000)
    m = easy21_model(17)
    best = score_policy(m, policy_iteration(m).policy)
    assert score_policy(m, agent.greedy_policy()).win_rate >= best.win_rate - 0.005


def _launch(tmp_path: Path, name: str, *sets: str) -> dict:
    args = ["--config", str(CONFIGS / name), "--out", str(tmp_path), "--no-progress"]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 0
    (run,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert (run / "learning_curve.png").is_file() and (run / "metrics.csv").is_file()
    return json.loads((run / "summary.json").read_text())


@pytest.mark.parametrize("name", ["easy21_qlearning.yaml", "easy21_mc.yaml"])
def test_learners_reach_target_through_launch(tmp_path, name):
    summary = _launch(tmp_path, name, "train.episodes=300000", "train.eval_every=20000")
    for key in ("win_rate", "expected_return", "optimal_win_rate", "optimal_expected_return", "episodes"):
        assert key in summary
    assert summary["optimal_win_rate"] == pytest.approx(0.52693, abs=1e-5)
    assert summary["episodes"] == 300000
    assert summary["win_rate"] >= summary["optimal_win_rate"] - 0.005
    assert summary["episodes_to_target"] is not None and summary["episodes_to_target"] <= 300000


@pytest.mark.parametrize("name", ["easy21_policy_iteration.yaml", "easy21_value_iteration.yaml"])
def test_dp_jobs_reach_optimum_through_launch(tmp_path, name):
    summary = _launch(tmp_path, name, "env.dealer_stick=16")
    assert summary["gap_to_optimum"] < 1e-9 and summary["max_value_gap_to_reference"] < 1e-9
    assert round(summary["win_rate"], 4) == 0.4793


@pytest.mark.parametrize("override,needle", [
    ("env.id=distirl/Nope-v0", "env.id"),
    ("env.id=CartPole-v1", "env.id"),
    ("env.dealer_stick=30", "env.dealer_stick"),
    ("agent.nope=1", "agent.nope"),
    ("agent.epsilon=1.5", "epsilon"),
    ("train.episodes=0", "train.episodes"),
])
def test_bad_input_is_a_clear_error_before_anything_runs(tmp_path, capsys, override, needle):
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        resolve_config(CONFIGS / "easy21_qlearning.yaml", [override])
    out = tmp_path / "out"
    assert main(["--config", str(CONFIGS / "easy21_qlearning.yaml"), "--out", str(out), "--set", override]) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()
