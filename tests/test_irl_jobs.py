"""IRL jobs through the real CLI path, and the MountainCar discretisation, model and demonstrations."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from distirl.cli import main as launch
from distirl.config import ConfigError
from distirl.envs import mountaincar as mc
from distirl.envs.tabular_mdp import MDPError, TabularMDP
from distirl.irl.reward_metrics import expected_value_difference, reward_correlation

REPO = Path(__file__).resolve().parent.parent


def _run(tmp_path: Path, config: str, *sets: str) -> Path:
    argv = ["--config", str(REPO / "configs" / config), "--out", str(tmp_path), "--no-progress"]
    for s in sets:
        argv += ["--set", s]
    assert launch(argv) == 0
    return next(p for p in tmp_path.iterdir() if (p / "summary.json").exists())


@pytest.mark.parametrize("config,sets", [
    ("irl_maxent_gridworld.yaml", ("env.size=6", "env.horizon=12", "maxent.iterations=40")),
    ("irl_mmp_gridworld.yaml", ("env.size=6", "env.horizon=12", "mmp.iterations=20")),
    ("irl_linear_gridworld.yaml", ("env.size=5",)),
    ("irl_deep_maxent_objectworld.yaml", ("env.size=6", "env.n_objects=6", "env.horizon=12", "deep.iterations=20")),
])
def test_tabular_job_recovers_a_useful_reward_and_figures_recompute(tmp_path, config, sets):
    folder = _run(tmp_path, config, *sets)
    summary = json.loads((folder / "summary.json").read_text())
    mdp = TabularMDP.load(str(folder / "mdp.npz"))
    reward = np.load(folder / "reward.npy")
    assert reward.shape == (mdp.n_states,) == (summary["n_states"],) and np.all(np.isfinite(reward))
    assert summary["fit_status"] == "ok" and summary["status"] == "completed"
    # anyone can recompute the figures from the saved arrays
    again = expected_value_difference(mdp, mdp.true_reward, reward)
    assert again["evd"] == pytest.approx(summary["evd"], abs=1e-9)
    assert again["evd_relative"] == pytest.approx(summary["evd_relative"], abs=1e-9)
    assert reward_correlation(mdp.true_reward, reward) == pytest.approx(summary["reward_correlation"])
    # the learned reward is useful: its optimal policy loses under 2 % of the optimal value (all four reach
    # below 0.1 % here), less than a tenth of what a random reward's policy loses, and it correlates with the truth
    random_evd = expected_value_difference(mdp, mdp.true_reward, np.random.default_rng(0).normal(size=mdp.n_states))
    assert summary["evd_relative"] < 0.02 and summary["evd"] < 0.1 * random_evd["evd"]
    assert summary["reward_correlation"] > 0.2
    assert (folder / "reward.png").exists()


def test_maxent_job_curve_table_and_means(tmp_path):
    folder = _run(tmp_path, "irl_maxent_gridworld.yaml", "env.size=5", "env.horizon=10", "maxent.iterations=20",
                  "curve.demo_counts=[1,8]", "curve.seeds=2")
    summary = json.loads((folder / "summary.json").read_text())
    assert [row["n_demos"] for row in summary["curve"]] == [1, 8]
    with open(folder / "evd_table.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [(int(r["n_demos"]), int(r["seed"])) for r in rows] == [(1, 0), (1, 1), (8, 0), (8, 1)]
    for mean in summary["curve"]:  # the summary's means are the table's
        sel = [float(r["evd_relative"]) for r in rows if int(r["n_demos"]) == mean["n_demos"]]
        assert mean["evd_relative"] == pytest.approx(np.mean(sel))
        assert mean["evd_relative_std"] == pytest.approx(np.std(sel))
    # 8 demonstrations suffice on a 5x5 grid: every seed under 2 % (measured below 0.1 %)
    eight = [r for r in rows if int(r["n_demos"]) == 8]
    assert all(float(r["evd_relative"]) < 0.02 and float(r["reward_correlation"]) > 0.3 for r in eight)
    assert (folder / "evd.png").exists()


@pytest.mark.parametrize("expert_mu", ["exact", "demos"])
def test_app_job_on_objectworld_matches_the_expert_features(tmp_path, expert_mu):
    cfg = tmp_path / "app.yaml"
    cfg.write_text("job: irl_app\nenv: {kind: objectworld, size: 6, n_objects: 6, features: continuous}\n"
                   f"app: {{method: max_margin, max_iterations: 20, epsilon: 0.001, expert_mu: {expert_mu}}}\n")
    assert launch(["--config", str(cfg), "--out", str(tmp_path / "out"), "--no-progress"]) == 0
    folder = next((tmp_path / "out").iterdir())
    summary = json.loads((folder / "summary.json").read_text())
    # converged within the 20 steps: a mixture of the learners matches mu_E to within epsilon
    assert summary["fit_status"] == "converged" and 1 <= summary["iterations"] <= 20
    assert summary["t"] <= 0.001 and summary["feature_match_error"] <= 0.001
    assert summary["rl_steps"] == summary["iterations"] - 1


def test_bad_config_values_are_config_errors(tmp_path):
    from distirl.jobs.training import run_training

    with pytest.raises(ConfigError, match="reward_cells"):
        run_training(REPO / "configs" / "irl_linear_gridworld.yaml", ["env.size=4", "env.reward_cells=[[9,9,1.0]]"],
                     out=tmp_path)
    assert launch(["--config", str(REPO / "configs" / "irl_maxent_gridworld.yaml"), "--out", str(tmp_path),
                   "--set", "maxent.iterations=0"]) == 2
    assert launch(["--config", str(REPO / "configs" / "irl_maxent_gridworld.yaml"), "--out", str(tmp_path),
                   "--set", "maxent.bogus=1"]) == 2
    with pytest.raises(ConfigError, match="irl_linear does not run on env.kind=mountaincar: it needs the expert"):
        run_training(REPO / "configs" / "irl_linear_gridworld.yaml", ["env.kind=mountaincar"], out=tmp_path)
    assert launch(["--config", str(REPO / "configs" / "irl_app_objectworld.yaml"), "--out", str(tmp_path),
                   "--set", "expert_mu=demos"]) == 2  # the setting is app.expert_mu


def test_discretise_matches_the_seed_layout_and_rejects_outside():
    obs = np.array([[-1.2, -0.07], [0.6, 0.07], [-0.5, 0.0], [0.0, -0.001]])
    dp, dv = mc.cell_width()
    expect = [0, 399, int((-0.5 + 1.2) / dp) + int(0.07 / dv) * 20, int(1.2 / dp) + int(0.069 / dv) * 20]
    assert mc.discretise(obs).tolist() == expect
    with pytest.raises(MDPError, match=r"'demos' index \(1, 2\)"):
        bad = np.zeros((2, 3, 2))
        bad[1, 2] = (0.9, 0.0)
        mc.discretise(bad, name="demos")


def test_committed_demos_have_the_seed_layout_and_replay_in_the_real_env():
    demos, lengths = mc.load_expert_demos(REPO / "data" / "demos" / "mountaincar_expert.npz")
    assert demos.shape == mc.DEMO_SHAPE and np.all(lengths <= 130)
    again, lengths2, returns = mc.record_expert_demos(n=2)
    assert np.allclose(again, demos[:2]) and np.array_equal(lengths2, lengths[:2])
    assert np.all(returns == -lengths2)  # -1 per step until the goal
    states, actions = mc.demos_to_states(demos, lengths)
    assert np.all(states[np.arange(130)[None, :] >= lengths[:, None]] == mc.GOAL)
    assert set(np.unique(actions[np.arange(130)[None, :] < lengths[:, None]])) <= {0, 2}


def test_demo_file_errors_name_the_file(tmp_path):
    with pytest.raises(MDPError, match="not found"):
        mc.load_expert_demos(tmp_path / "missing.npz")
    np.savez(tmp_path / "bad.npz", demos=np.zeros((2, 5, 2)), lengths=np.zeros(2))
    with pytest.raises(MDPError, match=r"bad.npz.*'demos'.*\(M, T, 3\)"):
        mc.load_expert_demos(tmp_path / "bad.npz")


def test_estimated_model_matches_direct_dynamics_on_a_cell():
    """P of one (cell, action) equals the histogram of next cells from the closed-form dynamics."""
    cell, a, n = 7 + 9 * 20, 2, 400
    counts = mc.sample_cell_transitions([cell], n, seed=3)[0, a]
    rng = np.random.default_rng([3, cell])
    dp, dv = mc.cell_width()
    hist = np.zeros(mc.N_STATES)
    for b in range(3):
        for _ in range(n):
            p = mc.POS_LOW + (cell % 20) * dp + rng.random() * dp
            v = mc.VEL_LOW + (cell // 20) * dv + rng.random() * dv
            if b != a:
                continue
            v = np.clip(v + (a - 1) * 0.001 + np.cos(3 * p) * (-0.0025), -0.07, 0.07)
            p = np.clip(p + v, -1.2, 0.6)
            if p == -1.2 and v < 0:
                v = 0.0
            hist[mc.GOAL if p >= 0.5 else int(mc.discretise(np.array([p, v])))] += 1
    assert np.array_equal(counts, hist)


def test_ray_estimator_equals_serial(ray_session):
    from distirl.actors.mdp_estimation import estimate_counts_ray

    serial = mc.sample_cell_transitions(range(mc.N_CELLS), 2, seed=5)
    parallel = estimate_counts_ray(2, 5, workers=2)
    assert np.array_equal(serial, parallel)


def test_goal_is_absorbing_and_true_reward_counts_steps():
    counts = mc.sample_cell_transitions(range(mc.N_CELLS), 2, seed=0)
    mdp = mc.mdp_from_counts(counts, mc.reset_distribution(50, 0), mc.MountainCarSpec())
    assert np.all(mdp.P[mc.GOAL, :, mc.GOAL] == 1.0)
    assert mdp.true_reward[mc.GOAL] == 0 and np.all(mdp.true_reward[:mc.GOAL] == -1)
    assert mdp.p0[mc.GOAL] == 0 and mdp.p0.sum() == pytest.approx(1)
