"""Plans searched as knots linearly interpolated over the horizon (``planner.knots``)."""
from __future__ import annotations

import numpy as np
import pytest

from distirl.planning.mpc import PlannerConfig, SequenceSpace, knot_matrix
from distirl.planning.optimizers import make_optimizer


@pytest.mark.parametrize("h,k", [(10, 2), (30, 7), (9, 9), (5, 3)])
def test_knot_matrix_interpolates_linearly_between_knots(h, k):
    w = knot_matrix(h, k)
    x = np.random.default_rng(0).standard_normal((k, 2))
    t_k = np.linspace(0, h - 1, k)
    want = np.stack([np.interp(np.arange(h), t_k, x[:, i]) for i in range(2)], axis=1)   # plain interpolation
    np.testing.assert_allclose(w @ x, want, atol=1e-12)
    assert np.all(w >= 0) and np.allclose(w.sum(axis=1), 1.0)                            # convex combinations
    if k == h:
        np.testing.assert_allclose(w, np.eye(h), atol=1e-12)


def test_sequence_space_keeps_plans_in_bounds_and_encodes_warm_starts():
    cfg = PlannerConfig(horizon=12, budget=40, population=20, knots=4)
    lo, hi = np.array([-1.0, 0.0]), np.array([1.0, 2.0])
    space = SequenceSpace(cfg, lo, hi)
    assert space.lower.shape == (4, 2)
    x = space.lower + (space.upper - space.lower) * np.random.default_rng(1).random((50, 4, 2))
    plans = space.expand(x)
    assert plans.shape == (50, 12, 2) and np.all(plans >= lo) and np.all(plans <= hi)
    # a plan that is itself piecewise linear between the knots is encoded exactly
    np.testing.assert_allclose(space.encode(plans[3]), x[3], atol=1e-12)
    flat = SequenceSpace(PlannerConfig(horizon=12, budget=40, population=20), lo, hi)
    np.testing.assert_array_equal(flat.expand(x), x)
    plan = plans[3]
    assert flat.encode(plan) is plan


def test_knot_search_finds_a_linear_target_that_the_full_search_only_approaches():
    """The cost is the distance to a ramp: in knot space the ramp is one point of 2 x 1 dimensions."""
    h = 20
    target = np.linspace(-0.8, 0.8, h)[:, None]
    cost = lambda p: ((p - target) ** 2).sum(axis=(1, 2))                   # noqa: E731
    lo, hi = np.array([-1.0]), np.array([1.0])
    errors = {}
    for k in (0, 2):
        cfg = PlannerConfig(optimizer="cem", horizon=h, budget=600, population=60, knots=k)
        res = SequenceSpace(cfg, lo, hi).search(make_optimizer(cfg.optimizer_config()), cost, None,
                                                np.random.default_rng(0))
        assert res.best.shape == (h, 1) and res.evaluations == 600
        errors[k] = cost(res.best[None])[0]
    assert errors[2] < 1e-3 < errors[0]


def test_bad_knots_are_rejected():
    for k in (1, 31, -1):
        with pytest.raises(ValueError, match=r"planner.knots must be 0 or in \[2, horizon=30\]"):
            PlannerConfig(horizon=30, knots=k)


def test_reference_bench_rejects_bad_knots_by_name(capsys):
    from distirl.tools import mpc_reference

    with pytest.raises(SystemExit):
        mpc_reference.main(["--env", "distirl/BallBalancer-v0", "--horizon", "4", "--knots", "9", "--episodes", "1"])
    assert "planner.knots must be 0 or in [2, horizon=4], got 9" in capsys.readouterr().err
