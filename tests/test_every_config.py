"""Every shipped config runs end to end for a few steps; its summary.json carries the run contract's keys, and only
numbers its job declares (``Job.summary_keys``, the metrics a sweep may name)."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from distirl.config import REPO_ROOT, load_yaml
from distirl.jobs import JOB_MODULES, JobContext, get_job
from distirl.jobs.training import run_training
from distirl.runs import CONTRACT_KEYS

CONFIGS = sorted((REPO_ROOT / "configs").glob("*.yaml"))

POLICY = ["run.total_env_steps=1", "learner.train_batch_size=256", "env.num_envs=2", "rollout.fragment_length=64",
          "eval.episodes=1", "eval.every_updates=1000", "ppo.compile=false"]   # tests/test_ppo_update.py compiles
SMOKE = {
    "ppo": POLICY, "trpo": POLICY, "reinforce": POLICY, "gail": POLICY, "vail": POLICY, "airl": POLICY,
    "gcl_continuous": POLICY, "pcl": POLICY,
    "sac": POLICY + ["sac.learning_starts=64", "sac.batch_size=32"],
    "td3": POLICY + ["td3.learning_starts=64", "td3.batch_size=32"],
    "dac": POLICY + ["sac.learning_starts=64", "sac.batch_size=32"],
    "bc": ["bc.epochs=1", "eval.episodes=1"],
    "easy21_qlearning": ["train.episodes=2000", "train.eval_every=1000"],
    "easy21_mc": ["train.episodes=2000", "train.eval_every=1000"],
    "easy21_sarsa_lambda": ["train.episodes=2000", "train.eval_every=1000"],
    "mpc": ["env.max_episode_steps=20", "model.hidden=16", "model.epochs=1", "planner.horizon=3",
            "planner.budget=20", "planner.population=10", "train.random_episodes=1", "train.iterations=1",
            "train.eval_episodes=1", "train.heldout_episodes=1"],
    "gcl": ["gcl.iterations=2", "maxent.iterations=2"],
    "search": ["domain.blocks=4", "domain.problems=2", "atomic.problems=1", "lrta.max_trials=50"],
    "irl_mountaincar": ["mountaincar.samples_per_cell=2", "mountaincar.eval_episodes=2", "mountaincar.mc_rollouts=2"],
}


def smoke_overrides(path: Path) -> list[str]:
    """Overrides that make the config's job run for a few steps (its own settings otherwise)."""
    data = load_yaml(path)
    job = data["job"]
    if job.startswith("irl_") and data.get("env", {}).get("kind") == "mountaincar":
        job = "irl_mountaincar"
    sets = list(SMOKE.get(job, []))
    if data.get("learner", {}).get("algorithm") == "td3":     # a DAC config on TD3: its section is td3
        sets = [s.replace("sac.", "td3.", 1) for s in sets]
    if data.get("planner", {}).get("knots"):
        sets.append("planner.knots=2")
    if job == "mpc" and data.get("model", {}).get("history"):
        sets.append("model.history=1")
    if "curve" in data:
        sets += ["curve.demo_counts=[4]", "curve.seeds=1"]
    return sets


@pytest.mark.slow
@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_every_shipped_config_runs_and_keeps_the_run_contract(tmp_path, path):
    folder = run_training(path, smoke_overrides(path) + ["run.name=smoke"], out=tmp_path,
                          ctx=JobContext(serial=True, progress=False))
    summary = json.loads((folder / "summary.json").read_text())
    missing = [k for k in CONTRACT_KEYS if k not in summary]
    assert not missing, f"{path.name}: summary.json lacks {missing}"
    job = get_job(load_yaml(path)["job"])
    undeclared = sorted(k for k, v in summary.items() if isinstance(v, (int, float)) and not isinstance(v, bool)
                        and not job.reports(k))
    assert not undeclared, f"{path.name}: its job reports numbers its Job's summary_keys lack: {undeclared}"
    assert summary["status"] == "completed" and summary["git"]["commit"]
    assert (folder / "config.yaml").is_file() and (folder / "metrics.csv").is_file()


def test_every_job_with_workers_takes_the_workers_flag():
    """``make run`` is ``launch.py --workers 2``: every job whose config has a ``workers`` section must accept it."""
    for name in JOB_MODULES:
        job = get_job(name)
        has_workers = "workers" in {f.name for f in dataclasses.fields(job.config_cls)}
        if has_workers:
            assert job.workers == "workers.num_workers", f"job {name!r} has a workers section but refuses --workers"
