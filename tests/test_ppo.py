"""GAE against a plain loop, PPO losses against hand-computed values, PPO learning CartPole serially."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from distirl.rl.gae import gae
from distirl.rl.ppo import clipped_surrogate_loss, clipped_value_loss


def gae_reference(r, v, nv, term, trunc, gamma, lam):
    """Textbook per-environment backward loop, one scalar at a time."""
    t_len, m = r.shape
    out = np.zeros((t_len, m))
    for j in range(m):
        a = 0.0
        for t in reversed(range(t_len)):
            bootstrap = 0.0 if term[t, j] else nv[t, j]
            delta = r[t, j] + gamma * bootstrap - v[t, j]
            if term[t, j] or trunc[t, j]:
                a = 0.0
            a = delta + gamma * lam * a
            out[t, j] = a
    return out


@pytest.mark.parametrize("seed", range(5))
def test_gae_matches_reference_loop(seed):
    rng = np.random.default_rng(seed)
    t_len, m = 37, 4
    r, v, nv = (rng.normal(size=(t_len, m)) for _ in range(3))
    term, trunc = rng.random((t_len, m)) < 0.1, rng.random((t_len, m)) < 0.1
    got = gae(r, v, nv, term, trunc, 0.97, 0.9)
    np.testing.assert_allclose(got, gae_reference(r, v, nv, term, trunc, 0.97, 0.9), rtol=1e-5, atol=1e-5)


def test_gae_bootstraps_on_truncation_but_not_termination():
    r = np.array([[1.0], [1.0]])
    v, nv = np.zeros((2, 1)), np.full((2, 1), 10.0)
    last_trunc = gae(r, v, nv, np.array([[False], [False]]), np.array([[False], [True]]), 0.5, 1.0)
    last_term = gae(r, v, nv, np.array([[False], [True]]), np.array([[False], [False]]), 0.5, 1.0)
    assert last_trunc[1, 0] == pytest.approx(1 + 0.5 * 10)
    assert last_term[1, 0] == pytest.approx(1.0)


def test_clipped_surrogate_hand_computed():
    # ratios e^0 = 1, e^0.5 = 1.6487, e^-0.5 = 0.6065 with advantages +1, +1, -1; clip 0.2
    old = torch.zeros(3)
    new = torch.tensor([0.0, 0.5, -0.5])
    adv = torch.tensor([1.0, 1.0, -1.0])
    # terms: min(1*1, 1*1) = 1; min(1.6487, 1.2) = 1.2; min(-0.6065, -0.8) = -0.8
    expected = -(1.0 + 1.2 - 0.8) / 3
    assert clipped_surrogate_loss(new, old, adv, 0.2).item() == pytest.approx(expected, rel=1e-6)


def test_clipped_value_loss_hand_computed():
    v, old, ret = torch.tensor([2.0, 0.0]), torch.tensor([0.0, 0.0]), torch.tensor([1.0, 1.0])
    # first: unclipped (2-1)^2 = 1, clipped (0+0.5-1)^2 = 0.25 -> 1; second: 1 and 1 -> 1
    assert clipped_value_loss(v, old, ret, 0.5).item() == pytest.approx(0.5 * (1 + 1) / 2)
    assert clipped_value_loss(v, old, ret, 0.0).item() == pytest.approx(0.5 * (1 + 1) / 2)
    v2 = torch.tensor([1.2, 0.0])  # clipped to 0.5 -> (0.5 - 1)^2 = 0.25 > (0.2)^2
    assert clipped_value_loss(v2, old, ret, 0.5).item() == pytest.approx(0.5 * (0.25 + 1) / 2)


@pytest.mark.slow
def test_ppo_learns_cartpole_serially(tmp_path):
    """The shipped CartPole config at its own budget (150k steps). Measured on an AMD EPYC (AVX2 only), seeds
    0-9: last training return 439-500 (median 500), greedy evaluation 476-500; at 80k steps it was 170-467, too
    close to any bar for another CPU's rounding. The bars below leave 89 and 76 of margin; a random policy scores
    about 22, so a broken loss fails them. Evaluation draws no training randomness, so evaluating every 50
    updates (and at the end) instead of every 5 leaves the training curve as it is and saves a third of the time."""
    from distirl.cli import main

    rc = main(["--config", "configs/cartpole_ppo.yaml", "--serial", "--no-progress", "--out", str(tmp_path),
               "--set", "eval.target_return=100000", "--set", "eval.every_updates=50"])
    assert rc == 0
    folder = tmp_path / "cartpole-ppo"
    summary = json.loads((folder / "summary.json").read_text())
    import csv

    rows = [r for r in csv.DictReader((folder / "metrics.csv").open()) if r.get("train_return")]
    # the mean return of the last 100 stochastic training episodes, not just the greedy evaluation
    assert float(rows[-1]["train_return"]) >= 350, rows[-1]["train_return"]
    assert summary["eval_return"] >= 400
