"""Scores of a learned reward against the hidden true one: expected value difference and correlation.

Reference: Levine, Popovic & Koltun (2011) for the expected value difference.
"""
from __future__ import annotations

import numpy as np

from distirl.envs.tabular_mdp import TabularMDP
from distirl.irl.exact_mdp import expected_value, optimal_policy


def expected_value_difference(mdp: TabularMDP, true_r: np.ndarray, learned_r: np.ndarray) -> dict[str, float]:
    """EVD: true value of the optimal policy minus that of the policy optimal for ``learned_r``.

    Levine et al. (2011): both values are ``E_{p0}[V]`` under the true reward and the discount;
    ``evd_relative`` divides by the optimal value.
    """
    pi_star = optimal_policy(mdp, true_r)
    pi_hat = optimal_policy(mdp, learned_r)
    v_star = expected_value(mdp, pi_star, true_r)
    v_hat = expected_value(mdp, pi_hat, true_r)
    evd = v_star - v_hat
    return {"evd": evd, "evd_relative": evd / abs(v_star) if v_star != 0 else float("nan"),
            "optimal_value": v_star, "learned_policy_value": v_hat}


def reward_correlation(true_r: np.ndarray, learned_r: np.ndarray) -> float:
    """Pearson correlation of learned and true reward over states (nan if either is constant)."""
    a, b = np.ravel(true_r), np.ravel(learned_r)
    if a.std() == 0 or b.std() == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def score_reward(mdp: TabularMDP, learned_r: np.ndarray) -> dict[str, float]:
    """EVD, relative EVD, optimal value and reward correlation of ``learned_r`` against ``mdp.true_reward``."""
    out = expected_value_difference(mdp, mdp.true_reward, learned_r)
    out["reward_correlation"] = reward_correlation(mdp.true_reward, learned_r)
    return out
