"""``launch.py sweep``: a tiny Ray Tune grid and a random search end to end, and bad sweep input."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import yaml

from distirl.actors.sweep import check_trials, override_text
from distirl.config import REPO_ROOT, ConfigError, parse_override
from distirl.jobs.training import resolve_config, sweep

BASE = str(REPO_ROOT / "configs" / "easy21_qlearning.yaml")


def _write(tmp_path: Path, **data) -> Path:
    body = {"name": "tiny", "base": BASE, "metric": "win_rate", "mode": "max",
            "fixed": {"train.episodes": 3000, "train.eval_every": 1500}}
    body.update(data)
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(body))
    return path


def _rows(root: Path) -> list[dict]:
    with (root / "trials.csv").open() as fh:
        return list(csv.DictReader(fh))


@pytest.mark.ray
def test_grid_sweep_writes_trials_heatmap_best(tmp_path, ray_session):
    sweep_file = _write(tmp_path, params={"agent.gamma": [0.5, 1.0], "agent.epsilon": {"grid": [0.1, 0.6]}})
    root = sweep(sweep_file, out=str(tmp_path / "runs"))
    assert ray_session.is_initialized()  # the shared Ray was reused, not shut down
    rows = _rows(root)
    assert sorted((float(r["agent.gamma"]), float(r["agent.epsilon"])) for r in rows) == [
        (0.5, 0.1), (0.5, 0.6), (1.0, 0.1), (1.0, 0.6)]
    assert (root / "heatmap.png").stat().st_size > 0
    for r in rows:  # every trial ran through launch.py's path into its own folder
        run = Path(r["run_dir"])
        assert run.parent == root / "trials"
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        assert cfg["agent"]["gamma"] == float(r["agent.gamma"]) and cfg["train"]["episodes"] == 3000
        summary = json.loads((run / "summary.json").read_text())
        assert summary["win_rate"] == pytest.approx(float(r["win_rate"]))
    best = json.loads((root / "best.json").read_text())
    assert best["value"] == pytest.approx(max(float(r["win_rate"]) for r in rows))
    assert best["num_trials"] == 4 and best["num_failed"] == 0


@pytest.mark.ray
def test_random_search_over_other_keys(tmp_path, ray_session):
    sweep_file = _write(tmp_path, name="rand", num_samples=2, metric="expected_return",
                        params={"agent.alpha": {"loguniform": [0.01, 0.3]}, "env.dealer_stick": {"choice": [16, 17]}},
                        fixed={"train.episodes": 2000, "train.eval_every": 2000, "agent.alpha_schedule": "constant"})
    root = sweep(sweep_file, out=str(tmp_path / "runs"))
    rows = _rows(root)
    assert len(rows) == 2
    for r in rows:
        assert 0.01 <= float(r["agent.alpha"]) <= 0.3 and int(r["env.dealer_stick"]) in (16, 17)
    assert (root / "heatmap.png").is_file()
    best = json.loads((root / "best.json").read_text())
    assert best["value"] == pytest.approx(max(float(r["expected_return"]) for r in rows))


@pytest.mark.parametrize("data,needle", [
    ({"params": {"agent.nope": [1, 2]}}, "agent.nope"),
    ({"params": {"env.dealer_stick": [17, 30]}}, "env.dealer_stick"),
    ({"params": {"agent.gamma": {"gaussian": [0, 1]}}}, "gaussian"),
    ({"params": {"agent.gamma": [0.5]}, "colour": "red"}, "colour"),
    ({"params": {"agent.gamma": {"uniform": [0.1, 1.0]}}, "search": "nosuch"}, "search"),
    ({"params": {"agent.gamma": [0.5]}, "search": "hyperopt"}, "grid"),
    ({"params": {"agent.gamma": {"uniform": [0.1, 1.0]}}, "search": "hyperopt"}, "search"),
    ({"params": {"agent.gamma": [0.5]}, "base": "configs/missing.yaml"}, "base"),
])
def test_bad_sweep_input_fails_before_ray(tmp_path, data, needle):
    with pytest.raises(ConfigError, match=needle):
        sweep(_write(tmp_path, **data), out=str(tmp_path / "runs"))
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("value", [1e-05, 0.1, 3.0, 2.5e10, 17, True, "constant", [1, 2]])
def test_override_text_round_trips_through_yaml(value):
    key, parsed = parse_override(override_text("a.b", value))
    assert key == ["a", "b"] and parsed == value and type(parsed) is type(value)


@pytest.mark.parametrize("name", ["easy21_qlearning.yaml", "easy21_mc.yaml"])
def test_shipped_sweeps_are_valid_10x10_grids(name):
    from distirl.actors.sweep import SweepConfig, check_trials, find_base, override_text
    from distirl.config import build, load_yaml

    path = REPO_ROOT / "configs" / "sweeps" / name
    cfg = build(SweepConfig, load_yaml(path), source=str(path))
    assert [len(v) for v in cfg.params.values()] == [10, 10]
    check_trials(cfg, find_base(cfg.base, path), [override_text(k, v) for k, v in cfg.fixed.items()], resolve_config)


PPO = str(REPO_ROOT / "configs" / "cartpole_ppo.yaml")


def test_trial_bundles_follow_each_jobs_actors():
    from distirl.jobs.training import trial_bundles

    ppo = trial_bundles(PPO, ["workers.num_workers=3", "workers.worker_cpus=0.5"])
    assert ppo == [("learner", 1.0)] + [(f"rollout worker {i}", 0.5) for i in range(3)]
    assert trial_bundles(PPO, ["workers.learner_cpus=2"])[0] == ("learner", 2.0)
    mpc = REPO_ROOT / "configs" / "mpc_pendulum.yaml"
    assert trial_bundles(mpc, ["actors.rollout_workers=2", "actors.collector_cpus=0.5"]) == [
        ("episode worker 0", 0.5), ("episode worker 1", 0.5)]
    assert [c for _, c in trial_bundles(mpc, ["actors.num_planners=3"])] == [1.0, 1.0, 1.0]
    assert trial_bundles(mpc) == [] and trial_bundles(BASE) == []


@pytest.mark.ray
def test_ppo_sweep_runs_each_trial_with_its_actors(tmp_path, ray_session):
    # driver 0.5 + learner 0.25 + one worker 0.25: both trials fit the 2-CPU test instance at once
    sweep_file = _write(tmp_path, name="ppo", base=PPO, metric="env_steps_per_s", cpus_per_trial=0.5,
                        params={"run.seed": [0, 1]},
                        fixed={"run.total_env_steps": 2048, "workers.num_workers": 1, "workers.worker_cpus": 0.25,
                               "workers.learner_cpus": 0.25, "eval.every_updates": 1, "eval.episodes": 1})
    root = sweep(sweep_file, out=str(tmp_path / "runs"))
    rows = _rows(root)
    assert sorted(int(r["run.seed"]) for r in rows) == [0, 1] and not any(r["error"] for r in rows)
    runs = {Path(r["run_dir"]) for r in rows}
    assert len(runs) == 2 and all(run.parent == root / "trials" for run in runs)
    for run in runs:
        summary = json.loads((run / "summary.json").read_text())
        assert summary["status"] == "completed" and summary["env_steps"] >= 2048 and summary["num_workers"] == 1
        assert yaml.safe_load((run / "config.yaml").read_text())["workers"]["worker_cpus"] == 0.25
    assert json.loads((root / "best.json").read_text())["num_failed"] == 0


@pytest.mark.ray
def test_sweep_refuses_a_trial_the_cluster_cannot_hold(tmp_path, ray_session):
    sweep_file = _write(tmp_path, name="big", base=PPO, metric="env_steps_per_s", cpus_per_trial=0.5,
                        params={"workers.num_workers": [1, 4]},
                        fixed={"workers.worker_cpus": 0.5, "workers.learner_cpus": 0.25})
    with pytest.raises(ConfigError, match=r"num_workers': 4}.*rollout worker 3 0.5 CPU; 2.75 CPUs in all.*has 2 CPU"):
        sweep(sweep_file, out=str(tmp_path / "runs"))
    assert not (tmp_path / "runs").exists() and ray_session.is_initialized()


@pytest.mark.parametrize("name,metric,bundles", [
    ("gail_hopper_seeds.yaml", "normalized_score", [[1.0, 1.0, 1.0, 1.0]] * 3),
    ("scaling_workers.yaml", "env_steps_per_s", [[1.0] * 3, [1.0] * 4, [1.0] * 6]),
])
def test_shipped_actor_sweeps_are_valid(name, metric, bundles):
    from distirl.actors.sweep import SweepConfig, find_base, trial_bundle_list, trial_samples
    from distirl.config import build, load_yaml
    from distirl.jobs.training import trial_bundles

    path = REPO_ROOT / "configs" / "sweeps" / name
    cfg = build(SweepConfig, load_yaml(path), source=str(path))
    base = find_base(cfg.base, path)
    fixed = [override_text(k, v) for k, v in cfg.fixed.items()]
    check_trials(cfg, base, fixed, resolve_config)
    assert cfg.metric == metric and base.name == "gail_hopper.yaml"
    plan = dict(bundles=trial_bundles, base=str(base), fixed=fixed, driver_cpus=cfg.cpus_per_trial)
    assert [[c for _, c in trial_bundle_list(s, **plan)] for s in trial_samples(cfg.params)] == bundles


def test_scaling_report_plots_the_metric_against_the_key(tmp_path):
    from distirl.actors.sweep import SweepConfig
    from distirl.actors.sweep_report import write_report

    cfg = SweepConfig(base="x.yaml", params={"workers.num_workers": [1, 2, 4]}, metric="env_steps_per_s",
                      scaling="workers.num_workers")
    rows = [{"trial_id": f"t{n}", "workers.num_workers": n, "error": "", "env_steps_per_s": 900.0 * n ** 0.8,
             "run_dir": ""} for n in (1, 2, 4)]
    best = write_report(tmp_path, cfg, rows)
    assert best["params"] == {"workers.num_workers": 4}
    assert (tmp_path / "scaling.png").stat().st_size > 0 and (tmp_path / "heatmap.png").is_file()
    with pytest.raises(ConfigError, match="scaling"):
        SweepConfig(base="x.yaml", params={"run.seed": [0]}, scaling="workers.num_workers")
