"""Bad sweep input is refused with a ConfigError naming the sweep file and the key, before Ray starts and before
anything is written; a sweep that fails after its trials ran leaves no trials.csv that looks complete. No test here
starts Ray: ``ensure_ray`` is replaced by one that fails the test."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from distirl.actors import sweep as sweep_mod
from distirl.actors.sweep import SweepConfig
from distirl.actors.sweep_report import write_report
from distirl.config import REPO_ROOT, ConfigError
from distirl.jobs.training import sweep

BASE = str(REPO_ROOT / "configs" / "easy21_qlearning.yaml")


@pytest.fixture(autouse=True)
def no_ray(monkeypatch):
    """Starting Ray fails the test: every check here must come first."""
    def refuse(address):
        raise AssertionError("Ray was started: the input was not checked before it")

    monkeypatch.setattr("distirl.actors.cluster.ensure_ray", refuse)


def _write(tmp_path: Path, **data) -> Path:
    body = {"name": "tiny", "base": BASE, "metric": "win_rate", "mode": "max", "params": {"agent.gamma": [0.5, 1.0]},
            "fixed": {"train.episodes": 3000, "train.eval_every": 1500}}
    body.update(data)
    path = tmp_path / "my_sweep.yaml"
    path.write_text(yaml.safe_dump(body))
    return path


def _refused(tmp_path: Path, key: str, overrides: tuple[str, ...] = (), **data) -> str:
    """Run the sweep; it must raise a ConfigError naming ``key`` and the sweep file, and write nothing."""
    path = _write(tmp_path, **data)
    with pytest.raises(ConfigError) as info:
        sweep(path, out=str(tmp_path / "runs"), overrides=overrides)
    message = str(info.value)
    assert key in message and str(path) in message, message
    assert not (tmp_path / "runs").exists()
    return message


# 1. the metric -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("metric", ["win_rat", "Win_Rate", "status", "versions", "normalized_score", ""])
def test_a_metric_the_job_does_not_report_is_refused_up_front(tmp_path, metric):
    message = _refused(tmp_path, "metric", metric=metric)
    assert "easy21_qlearning" in message and "win_rate" in message     # the job and the keys it does report


def test_the_metric_is_checked_against_the_base_configs_job(tmp_path):
    # normalized_score is an imitation job's key: refused for the tabular base ...
    _refused(tmp_path, "metric", metric="normalized_score")
    # ... and accepted for the GAIL one (the sweep then goes on to start Ray, which the fixture refuses)
    path = _write(tmp_path, base=str(REPO_ROOT / "configs" / "gail_hopper.yaml"), metric="normalized_score",
                  params={"run.seed": [0, 1]}, fixed={})
    with pytest.raises(AssertionError, match="Ray was started"):
        sweep(path, out=str(tmp_path / "runs"))


@pytest.mark.parametrize("name", sorted(p.name for p in (REPO_ROOT / "configs" / "sweeps").glob("*.yaml")))
def test_shipped_sweeps_name_a_metric_their_job_reports(name):
    from distirl.actors.sweep import check_fixed, check_metric, find_base, override_text
    from distirl.config import build, load_yaml
    from distirl.jobs.training import resolve_config

    path = REPO_ROOT / "configs" / "sweeps" / name
    cfg = build(SweepConfig, load_yaml(path), source=str(path))
    base = find_base(cfg.base, path)
    job = check_fixed(base, [(f"fixed.{k}", override_text(k, v)) for k, v in cfg.fixed.items()], resolve_config, path)
    assert job is not None and job[0] == load_yaml(base)["job"]
    check_metric(cfg, job, base, path)


def test_an_invalid_base_config_is_named_as_base(tmp_path):
    bad = tmp_path / "bad_base.yaml"
    bad.write_text("job: easy21_qlearning\ntrain: {nope: 1}\n")
    _refused(tmp_path, "key 'base'", base=str(bad))


# 1b. a failure after the trials ran ------------------------------------------------------------------------------

def _cfg() -> SweepConfig:
    return SweepConfig(base="x.yaml", params={"agent.gamma": [0.5, 1.0]}, metric="win_rate")


def test_a_sweep_whose_every_trial_failed_leaves_no_trials_csv(tmp_path):
    rows = [{"trial_id": f"t{i}", "agent.gamma": g, "error": "KeyError: boom", "run_dir": ""}
            for i, g in enumerate((0.5, 1.0))]
    with pytest.raises(RuntimeError, match="every trial failed.*trials-failed.csv"):
        write_report(tmp_path, _cfg(), rows)
    assert not (tmp_path / "trials.csv").exists() and not (tmp_path / "best.json").exists()
    assert "KeyError: boom" in (tmp_path / "trials-failed.csv").read_text()


def test_a_report_that_breaks_midway_leaves_no_trials_csv(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr("distirl.actors.sweep_report.plot_heatmap", broken)
    rows = [{"trial_id": "t0", "agent.gamma": 0.5, "error": "", "win_rate": 0.4, "run_dir": ""}]
    with pytest.raises(OSError, match="disk full"):
        write_report(tmp_path, _cfg(), rows)
    assert not (tmp_path / "trials.csv").exists() and (tmp_path / "trials-failed.csv").is_file()
    assert not (tmp_path / "best.json").exists()


def test_a_complete_report_writes_trials_csv_and_no_failed_one(tmp_path):
    rows = [{"trial_id": "t0", "agent.gamma": 0.5, "error": "", "win_rate": 0.4, "run_dir": ""},
            {"trial_id": "t1", "agent.gamma": 1.0, "error": "boom", "run_dir": ""}]
    best = write_report(tmp_path, _cfg(), rows)
    assert best["num_failed"] == 1 and (tmp_path / "trials.csv").is_file()
    assert not (tmp_path / "trials-failed.csv").exists() and not list(tmp_path.glob("*.partial"))


# 2. distributions ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("spec,needle", [
    ({"loguniform": [0, 0.5]}, "> 0"),
    ({"loguniform": [-1e-3, 0.5]}, "> 0"),
    ({"loguniform": [0.5, 0.01]}, "low < high"),
    ({"quniform": [0.1, 0.9, 0]}, "q"),
    ({"quniform": [0.1, 0.9, -0.1]}, "q"),
    ({"quniform": [0.9, 0.1, 0.1]}, "low < high"),
    ({"randint": [5, 5]}, "high"),
    ({"randint": [5, 2]}, "high"),
    ({"randint": [0.5, 3]}, "integer"),
    ({"uniform": [0.9, 0.1]}, "low < high"),
    ({"uniform": [0.5, 0.5]}, "low < high"),
    ({"uniform": ["a", 0.5]}, "number"),
    ({"uniform": [True, 0.5]}, "number"),
    ({"uniform": [0.1, float("inf")]}, "finite"),
    ({"randn": [0.5, 0]}, "sd"),
    ({"randn": [0.5, -1]}, "sd"),
    ({"choice": []}, "choice"),
    ({"choice": 0.5}, "choice"),
    ({"grid": []}, "grid"),
    ([], "grid"),
    ({"uniform": [0.1, 0.5, 0.9]}, "2"),
])
def test_bad_distribution_arguments_are_refused(tmp_path, spec, needle):
    message = _refused(tmp_path, "params.agent.alpha", params={"agent.alpha": spec},
                       search="random", fixed={"agent.alpha_schedule": "constant"})
    assert needle in message, message


def test_numbers_yaml_reads_as_strings_are_numbers(tmp_path):
    # PyYAML reads 1e-3 (no dot) as a string; the sweep reads it as the number it is
    path = tmp_path / "s.yaml"
    path.write_text(f"base: {BASE}\nparams:\n  agent.alpha: {{loguniform: [1e-3, 3e-1]}}\n")
    from distirl.config import build, load_yaml

    cfg = build(SweepConfig, load_yaml(path), source=str(path))
    assert cfg.params["agent.alpha"] == {"loguniform": [1e-3, 0.3]}


@pytest.mark.parametrize("spec", [{"uniform": [0.01, 0.3]}, {"loguniform": [1e-3, 0.3]}, {"quniform": [0.1, 0.3, 0.1]},
                                  {"randn": [0.1, 0.01]}, {"choice": [0.1, 0.2]}, {"grid": [0.1]}, [0.1, 0.2]])
def test_good_distributions_get_as_far_as_ray(tmp_path, spec):
    path = _write(tmp_path, params={"agent.alpha": spec}, fixed={"agent.alpha_schedule": "constant"},
                  search="variant_generator")
    with pytest.raises(AssertionError, match="Ray was started"):
        sweep(path, out=str(tmp_path / "runs"))


def test_randint_bounds_are_integers_and_high_is_exclusive(tmp_path):
    # the dealer sticks at 1 .. 21; randint's high is exclusive: [16, 22] never draws 22, [16, 23] may
    path = _write(tmp_path, params={"env.dealer_stick": {"randint": [16, 22]}}, search="random")
    with pytest.raises(AssertionError, match="Ray was started"):
        sweep(path, out=str(tmp_path / "runs"))
    _refused(tmp_path, "params.env.dealer_stick", params={"env.dealer_stick": {"randint": [16, 23]}},
             search="random")


# 3. fixed keys and --set ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("fixed,key", [
    ({"train.episodes": 3000, "train.nope": 1}, "fixed.train.nope"),
    ({"train.episodes": 3000, "env.dealer_stick": 30}, "fixed.env.dealer_stick"),
    ({"nosection.x": 1}, "fixed.nosection.x"),
])
def test_a_bad_fixed_key_is_named_as_fixed_in_the_sweep_file(tmp_path, fixed, key):
    message = _refused(tmp_path, key, fixed=fixed)
    assert "params." not in message, message


def test_a_bad_set_override_is_named_as_set(tmp_path):
    message = _refused(tmp_path, "--set train.nope=1", overrides=("train.nope=1",))
    assert "params." not in message and "fixed." not in message, message


def test_a_key_both_fixed_and_swept_is_refused(tmp_path):
    _refused(tmp_path, "fixed.agent.gamma", fixed={"agent.gamma": 0.5})


def test_a_bad_swept_value_names_params_and_the_sweep_file(tmp_path):
    _refused(tmp_path, "params.env.dealer_stick", params={"env.dealer_stick": [17, 30]})


def test_the_sweep_yaml_is_read_through_the_config_loader():
    """Duplicate keys: sweep.py reads its YAML with distirl.config's loader, whatever that loader refuses."""
    assert sweep_mod.load_yaml.__module__ == "distirl.config"
