"""The runner end to end: run-folder contract, resume, fault injection (serial and Ray), restarts."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from distirl.actors.runner import make_backend
from distirl.cli import main
from distirl.jobs.training import resolve_config
from distirl.nets.checkpoint import load_checkpoint
from distirl.rl.admission import SEQ_STRIDE
from distirl.runs import RunFolder
from distirl.transport.channel import TrajectorySender
from distirl.transport.wire import Message, encode

TINY = ["--set", "run.total_env_steps=4096", "--set", "eval.episodes=2", "--set", "eval.every_updates=2",
        "--set", "learner.train_batch_size=1024", "--set", "eval.target_return=1e9"]
SUMMARY_KEYS = {"eval_return", "env_steps", "wall_s", "env_steps_per_s", "restarts", "dropped_messages", "versions"}


def test_run_folder_contract_and_resume(tmp_path, capsys):
    out = subprocess.run([sys.executable, "launch.py", "--config", "configs/cartpole_ppo.yaml", "--serial",
                          "--no-progress", "--out", str(tmp_path), *TINY], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    folder = Path(out.stdout.strip().splitlines()[-1])  # the last line printed is the run folder, absolute
    assert folder.is_absolute() and folder.parent == tmp_path
    for name in ("config.yaml", "metrics.csv", "summary.json", "learning_curve.png", "checkpoints/last.pt",
                 "checkpoints/best.pt"):
        assert (folder / name).is_file(), name
    assert list((folder / "tb").glob("events.out.tfevents.*"))
    summary = json.loads((folder / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    rows = RunFolder(folder, tensorboard=False).rows
    evals = [(r["eval_return"], r["policy_version"]) for r in rows if isinstance(r.get("eval_return"), float)]
    assert len(evals) >= 2
    assert summary["best_eval_return"] == max(e for e, _ in evals)
    best_version = next(v for e, v in evals if e == summary["best_eval_return"])
    assert summary["best_eval_policy_version"] == best_version
    best_ckpt = load_checkpoint((folder / "checkpoints" / "best.pt").read_bytes())
    assert best_ckpt["version"] == best_version
    assert set(summary["versions"]) >= {"ray", "torch", "gymnasium", "mujoco"}
    assert summary["env_steps"] >= 4096
    first_version = summary["policy_version"]

    assert main(["--resume", str(folder), "--serial", "--no-progress", "--set", "run.total_env_steps=8192"]) == 0
    resumed = json.loads((folder / "summary.json").read_text())
    assert resumed["env_steps"] >= 8192
    assert resumed["policy_version"] > first_version  # versions continue from the checkpoint

    last = folder / "checkpoints" / "last.pt"            # a truncated checkpoint is refused, naming the file
    last.write_bytes(last.read_bytes()[:1000])
    assert main(["--resume", str(folder), "--serial", "--no-progress", "--set", "run.total_env_steps=12288"]) == 2
    err = capsys.readouterr().err
    assert str(last) in err and "last.prev.pt" in err and "not a readable distirl checkpoint" in err


def test_serial_worker_fault_is_restarted(tmp_path):
    _, cfg = resolve_config("configs/cartpole_ppo.yaml", ["workers.fail_worker=1", "workers.fail_at_step=600",
                                                          "learner.train_batch_size=1024"])
    backend = make_backend(cfg, num_workers=2, serial=True, address=None)
    try:
        metrics = [backend.train_step() for _ in range(3)]
        backend.broadcast()
    finally:
        backend.close()
    assert [m["policy_version"] for m in metrics] == [1, 2, 3]
    assert backend.restarts == 1
    assert metrics[-1].get("rejected_replayed_seq", 0) == 0      # the new incarnation's fragments are admitted
    assert backend.samplers[1].seq > SEQ_STRIDE


@pytest.mark.ray
def test_ray_worker_killed_mid_run_rejoins(ray_session):
    _, cfg = resolve_config("configs/cartpole_ppo.yaml", ["learner.train_batch_size=1024",
                                                          "workers.step_timeout_s=2"])
    backend = make_backend(cfg, num_workers=2, serial=False, address=None)
    try:
        for _ in range(2):
            backend.train_step()
            backend.broadcast()
        ray_session.kill(backend.workers[0], no_restart=False)
        # a stranger on the queue: garbage and a header that lies about its frame size
        intruder = TrajectorySender(backend.endpoint)
        intruder.send_frames([b"garbage"])
        intruder.send_frames(encode(Message("fragment", 9, 0, 0, {"obs": np.zeros(4, np.float32)}))[:1] + [b"x"])
        intruder.close()
        metrics = []
        for _ in range(6):
            metrics.append(backend.train_step())
            backend.broadcast()
        assert backend.restarts == 1
        assert metrics[-1]["policy_version"] == 8  # training went on through the kill and the garbage
        stats = ray_session.get(backend.workers[0].stats.remote(), timeout=30)
        assert stats["restarted"] and stats["steps"] > 0  # the new incarnation sends again
        assert metrics[-1]["dropped_messages"] == 2
        assert metrics[-1]["rejected_bad_header"] == 1 and metrics[-1]["rejected_size_mismatch"] == 1
    finally:
        backend.close()


@pytest.mark.ray
def test_ray_injected_env_fault_restarts_worker(ray_session, tmp_path):
    rc = main(["--config", "configs/cartpole_ppo.yaml", "--workers", "2", "--no-progress", "--out", str(tmp_path),
               "--set", "workers.fail_worker=1", "--set", "workers.fail_at_step=1500", *TINY])
    assert rc == 0
    summary = json.loads((tmp_path / "cartpole-ppo" / "summary.json").read_text())
    assert summary["restarts"] == 1
    assert summary["env_steps"] >= 4096 and not summary["serial"]


def test_learner_drops_fragments_older_than_max_policy_lag():
    from dataclasses import replace

    from distirl.actors.runner import backend_kwargs
    from distirl.rl.learner import Learner
    from distirl.rl.rollout import Sampler

    _, cfg = resolve_config("configs/cartpole_ppo.yaml", ["learner.max_policy_lag=1"])
    learner_kwargs, sampler_kwargs = backend_kwargs(cfg, 1)
    learner, sampler = Learner(**learner_kwargs), Sampler(**sampler_kwargs[0])
    learner.version = 3
    old, fresh = sampler.sample(), None
    sampler.policy_version = 2
    fresh = sampler.sample()
    assert learner.add(replace(old, policy_version=1)) is False
    assert learner.add(fresh) is True
    assert learner.dropped_stale == 1 and learner.pending_steps == fresh.num_steps
    assert learner.env_steps == old.num_steps + fresh.num_steps  # dropped data was still sampled


def test_best_logged_eval_names_the_evaluated_policy():
    from distirl.actors.evaluations import best_logged_eval

    rows = [{"step": 100, "env_steps": 100, "policy_version": 1, "eval_return": 5.0},
            {"step": 300, "env_steps": 300, "policy_version": 3, "eval_return": 9.0, "eval_env_steps": 200,
             "eval_policy_version": 2},                             # an asynchronous result, logged a version late
            {"step": 400, "env_steps": 400, "policy_version": 4, "eval_return": float("nan")}]
    assert best_logged_eval(rows) == (9.0, (200, 2))
    assert best_logged_eval(rows[:1]) == (5.0, (100, 1))
    assert best_logged_eval([]) == (-math.inf, (0, 0))
