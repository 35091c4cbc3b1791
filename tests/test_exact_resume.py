"""Exact resume: a serial run resumed from its checkpoint logs the same numbers and ends with the same weights as the
uninterrupted run; environment snapshots restore a running episode bit for bit."""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

import distirl.envs  # noqa: F401  (registers the distirl/ ids)
from distirl.config import ConfigError
from distirl.envs.snapshot import SnapshotError, env_state, set_env_state
from distirl.jobs import JobContext
from distirl.jobs.training import run_training
from distirl.lifecycle import previous_path
from distirl.nets.checkpoint import checkpoint_bytes, load_checkpoint
from distirl.runs import RunFolder

TIMING = {"wall_s", "env_steps_per_s"}
"""Logged columns that measure wall-clock time, the only ones allowed to differ."""

RUNS = {
    # (config, overrides, env steps per update); 6 updates straight vs 3 + resume + 3
    "ppo": ("configs/cartpole_ppo.yaml", ["learner.train_batch_size=1024", "ppo.epochs=2"], 1024),
    "sac": ("configs/sac_pendulum.yaml", ["sac.learning_starts=700", "sac.batch_size=64"], 200),
    "td3": ("configs/td3_pendulum.yaml", ["td3.learning_starts=700", "td3.batch_size=64"], 200),
    "gail": ("configs/gail_invertedpendulum.yaml", ["learner.train_batch_size=1024", "ppo.epochs=2",
                                                    "imitation.target_score=0"], 1024),
    "vail": ("configs/vail_hopper.yaml", ["learner.train_batch_size=1024", "ppo.epochs=2", "env.num_envs=4",
                                          "rollout.fragment_length=64"], 1024),
    "dac": ("configs/dac_invertedpendulum.yaml", ["sac.learning_starts=300", "sac.batch_size=64",
                                                  "imitation.target_score=0"], 250),
    # a replay buffer that has wrapped before the checkpoint
    "sac-full-buffer": ("configs/sac_pendulum.yaml", ["sac.learning_starts=300", "sac.batch_size=64",
                                                      "sac.buffer_size=450"], 200),
}
COMMON = ["eval.every_updates=2", "eval.episodes=2", "eval.target_return=1e9", "run.checkpoint_every=2"]


def _train(config: str, sets: list[str], out: Path, name: str, resume: Path | None = None) -> Path:
    ctx = JobContext(serial=True, progress=False, resume=resume)
    if resume is not None:
        return run_training(None, sets, ctx=ctx)
    return run_training(config, [*sets, f"run.name={name}"], out=out, ctx=ctx)


def _rows(folder: Path) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k not in TIMING} for r in RunFolder(folder, tensorboard=False).rows]


def _assert_same_tree(a: Any, b: Any, where: str = "checkpoint") -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{where}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            _assert_same_tree(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same_tree(x, y, f"{where}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), where
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), where
    else:
        assert a == b or (a != a and b != b), f"{where}: {a!r} != {b!r}"


@pytest.mark.parametrize("algorithm", sorted(RUNS))
def test_resumed_serial_run_matches_the_uninterrupted_one(algorithm, tmp_path, one_torch_thread):
    config, sets, per_update = RUNS[algorithm]
    sets = [*sets, *COMMON]
    full = [*sets, f"run.total_env_steps={6 * per_update}"]
    straight = _train(config, full, tmp_path, "straight")

    resumed = _train(config, [*sets, f"run.total_env_steps={3 * per_update}"], tmp_path, "resumed")
    first_leg = len(RunFolder(resumed, tensorboard=False).rows)
    _train(config, [f"run.total_env_steps={6 * per_update}"], tmp_path, "resumed", resume=resumed)

    a, b = _rows(straight), _rows(resumed)
    after = next(i for i, r in enumerate(a) if r["policy_version"] == 4)     # the first update after the checkpoint
    assert a[:after] == b[:after]
    assert any(isinstance(r.get("eval_return"), float) for r in a[after:])
    assert any(isinstance(r.get("train_return"), float) for r in a[after:])
    assert len(a) - after == len(b) - first_leg
    for i, (x, y) in enumerate(zip(a[after:], b[first_leg:])):
        assert x == y, f"row {i} after the checkpoint differs: " + str(
            {k: (x.get(k), y.get(k)) for k in set(x) | set(y) if x.get(k) != y.get(k)})
    last_a = load_checkpoint((straight / "checkpoints" / "last.pt").read_bytes())
    last_b = load_checkpoint((resumed / "checkpoints" / "last.pt").read_bytes())
    assert last_a["sampling"]["exact"]
    _assert_same_tree(last_a, last_b)


def test_a_run_killed_after_its_checkpoint_resumes_without_the_rows_it_redoes(tmp_path, one_torch_thread):
    """A run killed some updates after its last checkpoint: the resumed run drops the rows logged after it (and
    redoes them), its wall time continues from the checkpoint's, and its rows equal the uninterrupted run's."""
    config, sets, per_update = RUNS["ppo"]
    sets = [*sets, *COMMON]
    straight = _train(config, [*sets, f"run.total_env_steps={6 * per_update}"], tmp_path, "straight")
    killed = _train(config, [*sets, f"run.total_env_steps={5 * per_update}"], tmp_path, "killed")
    ckpt = killed / "checkpoints" / "last.pt"
    ckpt.write_bytes(previous_path(ckpt).read_bytes())          # the checkpoint of update 4: update 5 is lost
    assert load_checkpoint(ckpt.read_bytes())["version"] == 4
    before = RunFolder(killed, tensorboard=False).rows
    assert max(r["step"] for r in before) == 5 * per_update
    wall_at_4 = max(r["wall_s"] for r in before if r["step"] <= 4 * per_update and r.get("wall_s") is not None)
    _train(config, [f"run.total_env_steps={6 * per_update}"], tmp_path, "killed", resume=killed)

    rows = RunFolder(killed, tensorboard=False).rows
    updates = [r["step"] for r in rows if r.get("batch_steps") is not None]       # one row per update
    assert updates == sorted(set(updates)), "rows of the lost update are still in metrics.csv"
    assert _rows(killed) == _rows(straight)
    later = [r["wall_s"] for r in rows if r["step"] > 4 * per_update]
    assert later and all(w > wall_at_4 for w in later), (wall_at_4, later)
    assert all(r.get("wall_s") is not None for r in rows if r.get("eval_return") is not None), "an evaluation " \
        "row without its wall time"


def test_resuming_a_run_that_reached_its_target_says_so_and_a_raised_target_trains_on(tmp_path, one_torch_thread):
    config, sets, per_update = RUNS["ppo"]
    sets = [*sets, "eval.every_updates=2", "eval.episodes=2", "run.checkpoint_every=2",
            f"run.total_env_steps={8 * per_update}"]
    folder = _train(config, [*sets, "eval.target_return=1"], tmp_path, "done")    # any policy scores above 1
    before = (folder / "metrics.csv").read_bytes()
    assert max(r["step"] for r in RunFolder(folder, tensorboard=False).rows) < 8 * per_update   # it stopped early
    with pytest.raises(ConfigError, match="already reached its target return.*eval.target_return"):
        _train(config, [], tmp_path, "done", resume=folder)
    assert (folder / "metrics.csv").read_bytes() == before                    # nothing dropped or redone
    _train(config, ["eval.target_return=1e9"], tmp_path, "done", resume=folder)
    assert max(r["step"] for r in RunFolder(folder, tensorboard=False).rows) == 8 * per_update


def test_checkpoint_of_an_unsupported_env_says_so(tmp_path, caplog, one_torch_thread, monkeypatch):
    import distirl.envs.vector as vector

    def refuse(env: gym.Env) -> dict[str, Any]:
        raise SnapshotError("env 'CartPole-v1': cannot snapshot (test)")

    monkeypatch.setattr(vector, "env_state", refuse)
    config, sets, per_update = RUNS["ppo"]
    with caplog.at_level(logging.WARNING):
        folder = _train(config, [*sets, *COMMON, f"run.total_env_steps={2 * per_update}"], tmp_path, "inexact")
        ckpt = load_checkpoint((folder / "checkpoints" / "last.pt").read_bytes())
        assert ckpt["sampling"] == {"exact": False, "reason": "env 'CartPole-v1': cannot snapshot (test)"}
        _train(config, [f"run.total_env_steps={3 * per_update}"], tmp_path, "inexact", resume=folder)
    assert "cannot resume exactly" in caplog.text and "resume is not exact" in caplog.text
    assert load_checkpoint((folder / "checkpoints" / "last.pt").read_bytes())["version"] == 3


ENV_IDS = ["CartPole-v1", "Pendulum-v1", "Acrobot-v1", "MountainCarContinuous-v0", "InvertedPendulum-v5",
           "Hopper-v5", "Ant-v5", "distirl/Qube-v0", "distirl/BallBalancer-v0", "distirl/CartpoleSwing-v0",
           "distirl/Easy21-v0"]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_env_snapshot_restores_a_running_episode(env_id):
    """Snapshot mid-episode, restore into a copy reset with another seed (through checkpoint bytes), step both with
    the same actions across episode ends and time limits: every observation, reward and flag agrees."""
    original = gym.make(env_id)
    original.reset(seed=1)
    original.action_space.seed(2)
    for _ in range(17):
        *_, terminated, truncated, _ = original.step(original.action_space.sample())
        if terminated or truncated:
            original.reset()
    copy = gym.make(env_id)
    copy.reset(seed=99)
    set_env_state(copy, load_checkpoint(checkpoint_bytes(env_state(original))))
    for _ in range(250):                       # Pendulum's and the Quanser envs' time limits fall in this stretch
        action = original.action_space.sample()
        a, b = original.step(action), copy.step(action)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]
        if a[2] or a[3]:
            assert np.array_equal(original.reset()[0], copy.reset()[0])
    original.close()
    copy.close()


def test_env_snapshot_names_what_it_cannot_capture():
    from gymnasium.wrappers import RecordEpisodeStatistics

    env = RecordEpisodeStatistics(gym.make("CartPole-v1"))
    env.reset(seed=0)
    with pytest.raises(SnapshotError, match="'CartPole-v1'.*RecordEpisodeStatistics"):
        env_state(env)
    state = env_state(_reset(gym.make("Pendulum-v1")))
    with pytest.raises(SnapshotError, match="'CartPole-v1'.*Pendulum-v1"):
        set_env_state(_reset(gym.make("CartPole-v1")), state)


def _reset(env: gym.Env) -> gym.Env:
    env.reset(seed=0)
    return env


@pytest.mark.ray
def test_ray_resume_continues_the_learning_curve(ray_session, tmp_path):
    """With Ray the workers start fresh episodes, but the learner is restored: the first evaluations after a resume
    stay near the last one before it (a run restarted from scratch would fall back to a random policy's ~9)."""
    sets = ["learner.train_batch_size=1024", "eval.every_updates=4", "eval.episodes=5", "eval.target_return=1e9",
            "run.checkpoint_every=4", "eval.asynchronous=false"]
    ctx = JobContext(workers=2, progress=False)
    folder = run_training("configs/cartpole_ppo.yaml", [*sets, "run.total_env_steps=16384", "run.name=ray-resume"],
                          out=tmp_path, ctx=ctx)
    before = [r["eval_return"] for r in RunFolder(folder, tensorboard=False).rows
              if isinstance(r.get("eval_return"), float)]
    n_before = len(RunFolder(folder, tensorboard=False).rows)
    run_training(None, ["run.total_env_steps=20480"], ctx=JobContext(workers=2, progress=False, resume=folder))
    rows = RunFolder(folder, tensorboard=False).rows
    after = [r["eval_return"] for r in rows[n_before:] if isinstance(r.get("eval_return"), float)]
    assert before and after
    assert before[-1] > 40                                    # the first leg learned something to keep
    assert after[0] >= 0.5 * before[-1], (before, after)
    assert int(rows[n_before]["policy_version"]) > int(rows[n_before - 1]["policy_version"])  # versions go on
