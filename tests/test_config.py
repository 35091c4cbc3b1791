"""Strict configs: unknown keys, wrong types and unknown env ids fail before anything starts."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from distirl.cli import main
from distirl.config import ConfigError, apply_overrides, parse_override
from distirl.jobs.training import resolve_config

CONFIGS = sorted(Path("configs").glob("*.yaml"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_every_shipped_config_resolves(path):
    job, cfg = resolve_config(path)
    assert cfg.job == yaml.safe_load(path.read_text())["job"]


def write(tmp_path, text: str) -> Path:
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return p


def test_unknown_key_names_key_file_and_allowed(tmp_path):
    p = write(tmp_path, "job: ppo\nppo:\n  learning_rate: 0.1\n")
    with pytest.raises(ConfigError) as info:
        resolve_config(p)
    msg = str(info.value)
    assert "ppo.learning_rate" in msg and str(p) in msg and "'lr'" in msg


def test_wrong_type_names_the_key(tmp_path):
    p = write(tmp_path, "job: ppo\nppo:\n  epochs: many\n")
    with pytest.raises(ConfigError, match="ppo.epochs"):
        resolve_config(p)


def test_unknown_env_id_is_rejected_with_close_matches(tmp_path):
    p = write(tmp_path, "job: ppo\nenv:\n  id: Hoper-v5\n")
    with pytest.raises(ConfigError) as info:
        resolve_config(p)
    assert "Hoper-v5" in str(info.value) and "Hopper-v5" in str(info.value)


def test_unknown_job_lists_known_jobs(tmp_path):
    p = write(tmp_path, "job: dqn\n")
    with pytest.raises(ConfigError, match="known jobs"):
        resolve_config(p)


def test_invalid_value_names_section(tmp_path):
    p = write(tmp_path, "job: ppo\nppo:\n  gamma: 1.5\n")
    with pytest.raises(ConfigError, match="gamma"):
        resolve_config(p)


def test_overrides_reach_nested_keys_and_parse_yaml_values():
    data = apply_overrides({"run": {"seed": 0}}, ["run.seed=7", "env.kwargs.x=[1, 2]", "ppo.lr=1e-3"])
    assert data["run"]["seed"] == 7 and data["env"]["kwargs"]["x"] == [1, 2]
    assert parse_override("a=true") == (["a"], True)
    with pytest.raises(ConfigError):
        parse_override("novalue")


def test_every_training_config_accepts_budget_and_seed():
    for path in CONFIGS:
        _, cfg = resolve_config(path, ["run.total_env_steps=123", "run.seed=5"])
        assert (cfg.run.total_env_steps, cfg.run.seed) == (123, 5)


def test_cli_reports_config_errors_before_running(tmp_path, capsys):
    p = write(tmp_path, "job: ppo\nrun:\n  sed: 1\n")
    assert main(["--config", str(p), "--out", str(tmp_path / "runs")]) == 2
    assert "run.sed" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("value", ["0", "-1", "two"])
def test_workers_below_one_is_a_usage_error_naming_the_flag(tmp_path, capsys, value):
    with pytest.raises(SystemExit) as exc:
        main(["--config", "configs/cartpole_ppo.yaml", "--workers", value, "--out", str(tmp_path)])
    assert exc.value.code == 2 and "--workers" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())                 # nothing started, no run folder


def test_job_context_keeps_an_explicit_worker_count():
    from distirl.jobs import JobContext

    assert JobContext(workers=1).num_workers(4) == 1 and JobContext().num_workers(4) == 4
    with pytest.raises(ConfigError, match="--workers"):
        JobContext(workers=0)


@pytest.mark.parametrize("config, override, section, needs", [
    ("configs/trpo_qube.yaml", "ppo.gamma=0.5", "ppo", "learner.algorithm: ppo"),
    ("configs/expert_hopper.yaml", "trpo.max_kl=0.02", "trpo", "learner.algorithm: trpo"),
    ("configs/mpc_pendulum.yaml", "planner.sa.t0_scale=2.0", "planner.sa", "planner.optimizer: sa"),
    ("configs/gail_hopper.yaml", "vail.i_c=0.3", "vail", "job: vail"),
    ("configs/irl_maxent_gridworld.yaml", "mountaincar.horizon=50", "mountaincar", "env.kind: mountaincar"),
])
def test_a_section_the_job_does_not_use_is_an_error(config, override, section, needs):
    with pytest.raises(ConfigError) as info:
        resolve_config(config, [override])
    msg = str(info.value)
    assert f"section '{section}'" in msg and needs in msg and override.split("=")[0] in msg
    if section == "planner.sa":                        # the setting that uses it makes it valid
        assert resolve_config(config, [needs.replace(": ", "="), override])[1].planner.sa.t0_scale == 2.0
