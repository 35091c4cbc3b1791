"""Easy21: the exact model against plain reference loops and sampling; the issue's figures by DP."""
from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import distirl.envs  # noqa: F401
from distirl.config import ConfigError
from distirl.envs.easy21 import (
    Easy21Env,
    dealer_final_distribution,
    easy21_model,
    state_index,
    stick_outcomes,
)
from distirl.tabular.dp import policy_iteration
from distirl.tabular.exact import score_policy

CARDS = [(v, 2 / 30) for v in range(1, 11)] + [(-v, 1 / 30) for v in range(1, 11)]


def reference_dealer(first: int, stick: int) -> dict[int, float]:
    """Dealer outcome by pushing probability mass forward until (almost) none is left unabsorbed."""
    live = {first: 1.0}
    final: dict[int, float] = {}
    for _ in range(10_000):
        nxt: dict[int, float] = {}
        for s, m in live.items():
            if s >= stick:
                final[s] = final.get(s, 0.0) + m
                continue
            for c, p in CARDS:
                t = s + c
                if t < 1 or t > 21:
                    final[0] = final.get(0, 0.0) + m * p
                else:
                    nxt[t] = nxt.get(t, 0.0) + m * p
        live = nxt
        if sum(live.values()) < 1e-16:
            break
    return final


def reference_optimum(stick: int) -> tuple[float, float]:
    """Optimal expected return and win rate by dict value iteration and forward mass propagation."""
    dealer = {d: reference_dealer(d, stick) for d in range(1, 11)}

    def stick_value(d: int, p: int) -> tuple[float, float]:
        f = dealer[d]
        win = f.get(0, 0.0) + sum(m for k, m in f.items() if 0 < k < p)
        loss = sum(m for k, m in f.items() if k > p)
        return win - loss, win

    V = {(d, p): 0.0 for d in range(1, 11) for p in range(1, 22)}
    for _ in range(1000):
        new = {}
        for (d, p) in V:
            hit = sum(q * (V[(d, p + c)] if 1 <= p + c <= 21 else -1.0) for c, q in CARDS)
            new[(d, p)] = max(hit, stick_value(d, p)[0])
        delta = max(abs(new[k] - V[k]) for k in V)
        V = new
        if delta < 1e-14:
            break
    policy = {}
    for (d, p) in V:
        hit = sum(q * (V[(d, p + c)] if 1 <= p + c <= 21 else -1.0) for c, q in CARDS)
        policy[(d, p)] = "hit" if hit > stick_value(d, p)[0] else "stick"
    mass = {(d, p): 0.01 for d in range(1, 11) for p in range(1, 11)}
    wins = 0.0
    for _ in range(10_000):
        nxt: dict[tuple[int, int], float] = {}
        for (d, p), m in mass.items():
            if policy[(d, p)] == "stick":
                wins += m * stick_value(d, p)[1]
                continue
            for c, q in CARDS:
                if 1 <= p + c <= 21:
                    nxt[(d, p + c)] = nxt.get((d, p + c), 0.0) + m * q
        mass = nxt
        if sum(mass.values()) < 1e-16:
            break
    start_value = sum(V[(d, p)] for d in range(1, 11) for p in range(1, 11)) / 100
    return start_value, wins


@pytest.mark.parametrize("stick", [1, 12, 16, 17, 21])
def test_dealer_distribution_matches_forward_propagation(stick):
    D = dealer_final_distribution(stick)
    for first in range(1, 22):
        ref = reference_dealer(first, stick)
        want = np.zeros(22)
        for k, m in ref.items():
            want[k] = m
        np.testing.assert_allclose(D[first - 1], want, atol=1e-12, err_msg=f"first sum {first}")
        assert D[first - 1].sum() == pytest.approx(1.0, abs=1e-12)


def test_model_rows_match_a_plain_loop():
    m = easy21_model(17)
    win, draw, loss = stick_outcomes(17)
    for d in (1, 5, 10):
        for p in (1, 6, 11, 15, 21):
            s = state_index(d, p)
            row = np.zeros(210)
            bust = 0.0
            for c, q in CARDS:
                if 1 <= p + c <= 21:
                    row[state_index(d, p + c)] += q
                else:
                    bust += q
            np.testing.assert_allclose(m.P[s, 0], row, atol=1e-15)
            assert m.R[s, 0] == pytest.approx(-bust, abs=1e-15)
            assert m.P[s, 1].sum() == 0.0
            assert m.R[s, 1] == pytest.approx(win[d - 1, p - 1] - loss[d - 1, p - 1])
    assert np.allclose(win + draw + loss, 1.0)
    assert m.start.sum() == pytest.approx(1.0)


def test_issue_figures_by_exact_dp_and_by_an_independent_reference():
    for stick, want_return, want_win in ((17, 0.0631, 0.5269), (16, None, 0.4793)):
        model = easy21_model(stick)
        score = score_policy(model, policy_iteration(model).policy)
        ref_return, ref_win = reference_optimum(stick)
        assert score.expected_return == pytest.approx(ref_return, abs=1e-9)
        assert score.win_rate == pytest.approx(ref_win, abs=1e-9)
        assert round(score.win_rate, 4) == want_win
        if want_return is not None:
            assert round(score.expected_return, 4) == want_return


def _sigma_ok(counts: np.ndarray, probs: np.ndarray, n: int, k: float = 5.0) -> bool:
    sd = np.sqrt(np.maximum(probs * (1 - probs), 1e-12) / n)
    return bool(np.all(np.abs(counts / n - probs) <= k * sd + 1e-12))


def test_env_transitions_match_the_model_by_sampling():
    env = Easy21Env(dealer_stick=17)
    m = env.model
    env.reset(seed=0)
    n = 6000
    for d, p in ((3, 11), (10, 18)):
        s = state_index(d, p)
        counts = np.zeros(211)  # last = bust
        rewards = {1.0: 0, 0.0: 0, -1.0: 0}
        for _ in range(n):
            env.reset(options={"state": (d, p)})
            obs, r, term, trunc, info = env.step(0)
            counts[210 if term else state_index(int(obs[0]), int(obs[1]))] += 1
            env.reset(options={"state": (d, p)})
            rewards[env.step(1)[1]] += 1
        probs = np.concatenate([m.P[s, 0], [1 - m.P[s, 0].sum()]])
        assert _sigma_ok(counts, probs, n)
        win, draw, loss = (x[d - 1, p - 1] for x in stick_outcomes(17))
        assert _sigma_ok(np.array([rewards[1.0], rewards[0.0], rewards[-1.0]]), np.array([win, draw, loss]), n)


def test_make_selects_variant_and_passes_env_checker():
    env = gymnasium.make("distirl/Easy21-v0", dealer_stick=16)
    assert env.unwrapped.dealer_stick == 16
    assert env.observation_space == gymnasium.spaces.MultiDiscrete([11, 22])
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs) and 1 <= obs[0] <= 10 and 1 <= obs[1] <= 10


def test_same_seed_same_episode_and_observations_in_space():
    def episode(seed):
        env = Easy21Env()
        out = [tuple(env.reset(seed=seed)[0])]
        for _ in range(200):
            obs, r, term, trunc, info = env.step(0 if len(out) % 3 else 1)
            assert env.observation_space.contains(obs)
            out.append((tuple(obs), r))
            if term:
                out.append(tuple(env.reset()[0]))
        return out

    assert episode(7) == episode(7)
    assert episode(7) != episode(8)


def test_bust_observation_and_finished_game():
    env = Easy21Env()
    env.reset(seed=0, options={"state": (5, 21)})
    for _ in range(100):
        obs, r, term, _, info = env.step(0)
        if term:
            break
        env.reset(options={"state": (5, 21)})
    assert term and r == -1.0 and obs[1] == 0 and not 1 <= info["player_sum"] <= 21
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


@pytest.mark.parametrize("bad", [0, 22, -3, 16.5, True, "17"])
def test_out_of_range_dealer_stick_is_a_clear_error(bad):
    with pytest.raises(ConfigError, match="dealer_stick"):
        gymnasium.make("distirl/Easy21-v0", dealer_stick=bad)
