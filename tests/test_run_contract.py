"""The run contract every job keeps: summary.json's keys and status, and what ``--workers`` means."""
from __future__ import annotations

import json
import subprocess

import pytest

from distirl.cli import main
from distirl.config import REPO_ROOT, ConfigError
from distirl.jobs import Job, JobContext
from distirl.jobs.training import run_training
from distirl.runs import CONTRACT_KEYS

VI = str(REPO_ROOT / "configs" / "easy21_value_iteration.yaml")


def test_summary_carries_the_contract_keys(tmp_path):
    path = run_training(VI, ["run.name=vi"], out=tmp_path, ctx=JobContext(progress=False))
    summary = json.loads((path / "summary.json").read_text())
    missing = [k for k in CONTRACT_KEYS if k not in summary]
    assert not missing, missing
    assert summary["status"] == "completed" and summary["restarts"] == 0 and summary["env_steps"] == 0
    assert summary["eval_return"] == pytest.approx(summary["expected_return"])
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True).stdout.strip()
    assert summary["git"]["commit"] == head and isinstance(summary["git"]["dirty"], bool)
    assert set(summary["cpu"]["flags"]) >= {"avx2", "avx512f", "avx512_bf16", "amx_bf16"}


def test_a_job_that_fails_leaves_a_failed_summary(tmp_path, monkeypatch):
    from distirl.jobs import tabular

    def boom(cfg, folder, ctx):
        folder.log(1, {"win_rate": 0.5})
        raise RuntimeError("the solver diverged")

    job = tabular.JOBS["easy21_value_iteration"]
    monkeypatch.setitem(tabular.JOBS, "easy21_value_iteration", Job(config_cls=job.config_cls, run=boom))
    with pytest.raises(RuntimeError, match="diverged"):
        run_training(VI, ["run.name=vi"], out=tmp_path, ctx=JobContext(progress=False))
    summary = json.loads((tmp_path / "vi" / "summary.json").read_text())
    assert summary["status"] == "failed" and "the solver diverged" in summary["error"]
    assert (tmp_path / "vi" / "metrics.csv").read_text().count("\n") == 2      # what it logged is kept


def test_workers_is_refused_where_a_job_has_none(tmp_path, capsys):
    assert main(["--config", VI, "--workers", "2", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--workers" in err and "easy21_value_iteration" in err
    assert not any(tmp_path.iterdir())


def test_workers_sets_the_mpc_jobs_rollout_workers():
    from distirl.jobs.mpc import with_workers
    from distirl.jobs.training import resolve_config

    _, cfg = resolve_config(REPO_ROOT / "configs" / "mpc_pendulum.yaml")
    assert with_workers(cfg, None) is cfg and with_workers(cfg, 3).actors.rollout_workers == 3
    _, planners = resolve_config(REPO_ROOT / "configs" / "mpc_pendulum.yaml", ["actors.num_planners=2"])
    with pytest.raises(ConfigError, match="--workers 2"):
        with_workers(planners, 2)


def test_runs_started_together_with_one_name_get_folders_of_their_own(tmp_path):
    import threading

    from distirl.runs import RunFolder

    barrier, paths = threading.Barrier(8), []

    def start() -> None:
        barrier.wait()
        paths.append(RunFolder.create(tmp_path, "same", "ppo", tensorboard=False).path)

    threads = [threading.Thread(target=start) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert len(paths) == 8 and len(set(paths)) == 8 and tmp_path / "same" in paths
    folder = RunFolder(paths[0], tensorboard=False)
    folder.log(10, {"x": 1.0})
    assert RunFolder(paths[0], tensorboard=False).rows == [{"step": 10, "x": 1.0}]
