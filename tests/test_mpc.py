"""The mpc job: bad input rejected before anything runs, a tiny end-to-end run, and planner actors whose
sharded scoring equals single-process scoring."""
from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

from distirl.cli import main as cli_main
from distirl.config import ConfigError
from distirl.jobs import JobContext
from distirl.jobs.mpc import run_mpc
from distirl.jobs.training import resolve_config
from distirl.planning.dynamics import DynamicsConfig, DynamicsModel
from distirl.planning.mpc import LocalPlanner, PlannerConfig, sequence_cost
from distirl.planning.tasks import make_task, pendulum_reward
from distirl.runs import RunFolder
from distirl.tools import mpc_reference

TINY = ["env.max_episode_steps=20", "model.hidden=16", "model.epochs=2", "planner.horizon=3",
        "planner.budget=20", "planner.population=10", "train.random_episodes=1", "train.iterations=1",
        "train.eval_episodes=2", "train.heldout_episodes=1"]


@pytest.mark.parametrize("override,match", [
    ("planner.optimizer=pso", r"planner.optimizer.*'pso' is not one of \['rs', 'sa', 'abc', 'cem'\]"),
    ("planner.horizon=0", "planner.horizon must be >= 1"),
    ("planner.population=0", "planner.population must be >= 1"),
    ("planner.budget=5", r"planner.budget \(5\) must be >= planner.population"),
    ("env.id=distirl/NoSuchEnv-v0", "unknown env id 'distirl/NoSuchEnv-v0'"),
    ("planner.bogus=1", "unknown key 'planner.bogus'"),
    ("model.history=-1", "model.history must be >= 0"),
])
def test_bad_config_is_rejected(override, match):
    with pytest.raises(ConfigError, match=match):
        resolve_config("configs/mpc_pendulum.yaml", [override])


@pytest.mark.parametrize("low,high,match", [
    ([-1.0, -1.0], [1.0, 1.0], "the action space has 1 dims"),
    ([1.0], [-1.0], r"index 0 has \[1.0, -1.0\]"),
    ([-3.0], [1.0], "leaves the action space"),
])
def test_bounds_not_matching_action_space_fail_before_running(tmp_path, low, high, match):
    _, cfg = resolve_config("configs/mpc_pendulum.yaml", TINY + [f"env.action_low={low}", f"env.action_high={high}"])
    folder = RunFolder(tmp_path / "r", tensorboard=False)
    with pytest.raises(ConfigError, match=match):
        run_mpc(cfg, folder, JobContext())
    assert folder.rows == []                            # nothing ran


def test_tiny_pendulum_job_end_to_end(tmp_path):
    args = ["--config", "configs/mpc_pendulum.yaml", "--out", str(tmp_path), "--no-progress",
            "--set", "run.name=tiny", "--set", "planner.optimizer=abc"] + sum((["--set", o] for o in TINY), [])
    assert cli_main(args) == 0
    summary = json.loads((tmp_path / "tiny" / "summary.json").read_text())
    for key in ("optimizer", "planning_ms_per_step", "model_one_step_mse", "candidates_per_s"):
        assert key in summary
    assert summary["optimizer"] == "abc"
    assert summary["env_steps"] == 20 * 2              # one random + one controller episode
    assert summary["eval_env_steps"] == 20 * 2 and len(summary["eval_returns"]) == 2
    assert summary["evaluations_per_plan"] <= 20
    assert np.isfinite(summary["eval_return_mean"]) and summary["model_one_step_mse"] > 0
    # the saved model, replanned on the run's evaluation seeds, gives the run's evaluation returns
    res = mpc_reference.main(["--model", str(tmp_path / "tiny"), "--episodes", "2"])
    assert res["returns"] == [round(r, 2) for r in summary["eval_returns"]]
    res = mpc_reference.main(["--model", str(tmp_path / "tiny"), "--episodes", "1", "--set", "planner.budget=10"])
    assert res["budget"] == 10 and res["planning_ms_per_plan"] > 0


def test_saved_dynamics_model_round_trip_and_bad_files(tmp_path):
    cfg = DynamicsConfig(hidden=8, epochs=1)
    m = DynamicsModel(state_dim=3, action_dim=1, config=cfg, seed=0)
    rng = np.random.default_rng(0)
    s, a = rng.standard_normal((64, 3)).astype(np.float32), rng.standard_normal((64, 1)).astype(np.float32)
    m.train(s, a, s + 0.1 * a)
    m.save(tmp_path / "m.npz")
    m2 = DynamicsModel(state_dim=3, action_dim=1, config=cfg, seed=1)
    m2.load(tmp_path / "m.npz")
    assert m2.version == m.version == 1
    np.testing.assert_array_equal(m2.predict(s, a), m.predict(s, a))
    with pytest.raises(ValueError, match=r"'weights.0' has shape \(1, 4, 8\).*expects \(1, 4, 16\)"):
        DynamicsModel(state_dim=3, action_dim=1, config=DynamicsConfig(hidden=16), seed=0).load(tmp_path / "m.npz")
    w = dict(np.load(tmp_path / "m.npz"))
    del w["out_std"]
    np.savez(tmp_path / "bad.npz", **w)
    with pytest.raises(ValueError, match=r"bad.npz: no 'out_std'"):
        m2.load(tmp_path / "bad.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"junk.npz: not a readable dynamics model file"):
        m2.load(tmp_path / "junk.npz")
    with pytest.raises(ConfigError, match="no .*config.yaml"):
        mpc_reference.main(["--model", str(tmp_path)])


def test_pendulum_reward_matches_env():
    env = gym.make("Pendulum-v1")
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = rng.uniform(-3, 3, 1).astype(np.float32)          # beyond the bounds: the env clips
        nxt, r, *_ = env.step(a)
        assert pendulum_reward(obs[None].astype(np.float64), a[None], nxt[None])[0] == pytest.approx(r, rel=1e-5)
        obs = nxt


@pytest.mark.parametrize("knots", [0, 2])
def test_planner_actor_shards_equal_single_process(ray_session, knots):
    from distirl.actors.planner import PlannerPool

    env = gym.make("Pendulum-v1")
    task = make_task(env)
    mcfg = DynamicsConfig(hidden=16, epochs=2)
    model = DynamicsModel(state_dim=3, action_dim=1, config=mcfg, seed=0)
    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, (200, 3)).astype(np.float32)
    a = rng.uniform(-2, 2, (200, 1)).astype(np.float32)
    model.train(s, a, s + 0.1 * a)
    pcfg = PlannerConfig(optimizer="rs", horizon=4, budget=60, population=30, knots=knots)
    lo, hi = np.array([-2.0]), np.array([2.0])
    pool = PlannerPool(num_planners=2, mode="shard", env="Pendulum-v1", env_kwargs={}, model_config=mcfg,
                       planner=pcfg, lower=lo, upper=hi, state_dim=3, action_dim=1, seed=0)
    try:
        pool.set_weights(model.get_weights(), model.version)
        obs = np.array([1.0, 0.0, 0.5], np.float32)
        cands = rng.uniform(-2, 2, (31, 4, 1))            # odd size: unequal shards
        want = sequence_cost(model, task, obs, cands, pcfg)
        assert np.allclose(pool.score(obs, cands), want, rtol=1e-6, atol=1e-7)
        local = LocalPlanner(model=model, task=task, config=pcfg, lower=lo, upper=hi)
        r_local = local.plan(obs, None, np.random.default_rng(5))
        r_pool = pool.plan(obs, None, np.random.default_rng(5))
        assert np.array_equal(r_local.best, r_pool.best) and r_pool.cost == pytest.approx(r_local.cost, rel=1e-6)
        assert r_pool.evaluations == 60
        pool.mode = "restarts"                              # each actor: budget / 2 with its own seed
        r_rs = pool.plan(obs, None, np.random.default_rng(6))
        assert r_rs.evaluations == 60
        assert r_rs.cost == pytest.approx(float(sequence_cost(model, task, obs, r_rs.best[None], pcfg)[0]), rel=1e-6)
        if knots:                                           # the plans are the straight lines between 2 knots
            np.testing.assert_allclose(np.diff(r_rs.best, n=2, axis=0), 0.0, atol=1e-9)
            np.testing.assert_allclose(np.diff(r_pool.best, n=2, axis=0), 0.0, atol=1e-9)
        with pytest.raises(Exception, match="holds model version"):
            pool.version = 99
            pool.score(obs, cands)
    finally:
        pool.close()


def test_cartpole_held_criterion_against_angles():
    from distirl.jobs.mpc import cartpole_held, second_half_deviation
    from distirl.planning.loop import Episode

    def episode(th: np.ndarray, terminated: bool = False) -> Episode:
        obs = np.stack([np.zeros_like(th), np.sin(th), np.cos(th), np.zeros_like(th), np.zeros_like(th)], 1)
        return Episode(obs=obs.astype(np.float32), actions=np.zeros((len(th) - 1, 1), np.float32), ret=0.0,
                       env_steps=len(th) - 1, terminated=terminated)

    swing = np.linspace(0.0, np.pi - 0.1, 5)                       # hanging, then swinging up
    held = episode(np.concatenate([swing, np.full(5, -np.pi + 0.15)]))   # second half 0.15 rad from upright
    wobble = episode(np.concatenate([swing, [np.pi - 0.05, np.pi - 0.3, np.pi, np.pi, np.pi]]))
    assert second_half_deviation(held) == pytest.approx(0.15, abs=1e-6)
    assert second_half_deviation(wobble) == pytest.approx(0.3, abs=1e-6)
    assert cartpole_held([held, wobble, episode(held.obs[:, 1] * 0 + np.pi, terminated=True)]) == 1


def test_scoring_bench_runs_both_dtypes_against_a_float32_loop():
    from bench import mpc as bench_mpc

    res = bench_mpc.main(["--hidden", "16", "--dtype", "float32,bfloat16", "--population", "20", "--horizon", "3",
                          "--repeats", "1", "--loop-candidates", "2", "--actors", ""])
    rows = res["scoring"]
    assert [(r["hidden"], r["dtype"], r["population"]) for r in rows] == [(16, "float32", 20), (16, "bfloat16", 20)]
    for r in rows:
        assert r["batched_candidates_per_s"] > 0 and r["loop_candidates_per_s"] > 0
        # one repeat: the paired ratio is the ratio of the two rates
        assert r["batched_over_loop"] == pytest.approx(r["batched_candidates_per_s"] / r["loop_candidates_per_s"])
        ratio = r["batched_candidates_per_cpu_s"] / r["loop_candidates_per_cpu_s"]
        assert r["batched_over_loop_cpu"] == pytest.approx(ratio)


@pytest.mark.parametrize("env_id", ["distirl/BallBalancer-v0", "distirl/Qube-v0"])
def test_exact_state_env_model_follows_the_environment(env_id):
    from distirl.planning.dynamics import EnvModel

    env = mpc_reference.FullStateObservation(gym.make(env_id))
    model = EnvModel(env, action_repeat=3, full_state=True)
    z, _ = env.reset(seed=4)
    assert z.shape == (model.z_dim,) and model.z_dim == model.state_dim + env.unwrapped.state_dim
    rng = np.random.default_rng(4)
    for _ in range(5):
        a = rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32)
        pred = model.predict(z[None], a[None])[0]
        for _ in range(3):
            z, *_ = env.step(a)
        np.testing.assert_allclose(pred, z, rtol=1e-5, atol=1e-6)
    res = mpc_reference.main(["--env", "distirl/BallBalancer-v0", "--action-repeat", "10", "--horizon", "4",
                              "--budget", "20", "--population", "10", "--knots", "2", "--exact-state",
                              "--episodes", "1"])
    assert res["exact_state"] and res["knots"] == 2 and 0 < res["return_mean"] <= 1000


def test_open_loop_search_beats_doing_nothing_and_plays_its_plan():
    from bench import open_loop
    from distirl.planning.dynamics import EnvModel

    env = mpc_reference.FullStateObservation(gym.make("distirl/BallBalancer-v0", max_episode_steps=200))
    model = EnvModel(env, action_repeat=10, full_state=True)
    task = make_task(env)
    z0, _ = env.reset(seed=3)
    plan = open_loop.best_open_loop_plan(env, model, z0, decisions=20, knots=4, iterations=10, population=50,
                                         terminal_penalty=50.0, seed=3)
    assert plan.shape == (20, 2) and np.all(np.abs(plan) <= 5.0)
    cfg = PlannerConfig(horizon=20, budget=1, population=1, terminal_penalty=50.0)
    cost, idle = sequence_cost(model, task, z0, np.stack([plan, np.zeros_like(plan)]), cfg)
    assert cost < idle
    # the planner's rewards are the environment's at the decision steps; play() sums every step's
    env.reset(seed=3)
    decision_rewards, all_rewards = [], []
    for a in plan:
        for _ in range(10):
            _, r, *_ = env.step(a.astype(np.float32))
            all_rewards.append(r)
        decision_rewards.append(r)
    assert -cost == pytest.approx(sum(decision_rewards), rel=1e-4)
    assert open_loop.play(env, plan, 3, 10) == pytest.approx(sum(all_rewards), rel=1e-9)


def test_planner_pool_that_cannot_be_placed_says_so(ray_session):
    import time

    from distirl.actors.planner import PlannerPool
    from distirl.config import ConfigError

    @ray_session.remote(num_cpus=2)
    class Holder:
        def ping(self) -> int:
            return 1

    holder = Holder.remote()
    ray_session.get(holder.ping.remote())                      # another job holds every CPU
    try:
        t0 = time.monotonic()
        with pytest.raises(ConfigError, match=r"could not place planner actor 0, planner actor 1 within 2 s.*"
                                              r"2 planner actors x 1 CPU.*0 free"):
            PlannerPool(num_planners=2, mode="shard", env="Pendulum-v1", env_kwargs={},
                        model_config=DynamicsConfig(hidden=16), planner=PlannerConfig(optimizer="rs", horizon=4),
                        lower=np.array([-2.0]), upper=np.array([2.0]), state_dim=3, action_dim=1, seed=0,
                        place_timeout_s=2)
        assert time.monotonic() - t0 < 20
    finally:
        ray_session.kill(holder)
