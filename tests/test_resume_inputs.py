"""Bad input to ``--resume`` and to the run-folder paths: each is a ConfigError naming the file or key, raised before
anything is written, so a refused resume leaves the run it names as it was (config.yaml, metrics.csv, summary.json,
checkpoints)."""
from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import torch

from distirl.cli import main
from distirl.config import ConfigError
from distirl.jobs import JOB_MODULES, Job, JobContext, get_job
from distirl.jobs.training import resolve_config, run_training
from distirl.nets.checkpoint import checkpoint_bytes, load_checkpoint
from distirl.rl.learner import Learner

SERIAL = JobContext(serial=True, progress=False)
RESUMABLE = {"ppo", "trpo", "reinforce", "sac", "td3", "pcl", "gail", "vail", "airl", "dac", "gcl_continuous"}
"""The jobs on the actor-learner spine, whose checkpoints hold everything a run continues from."""
KEPT = ("config.yaml", "metrics.csv", "summary.json", "checkpoints/last.pt")


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Path]:
    """``made(config, *sets)``: a finished run of ``configs/<config>.yaml`` with no training steps (an evaluation and
    a checkpoint, about a second), made once per module and argument list."""
    root = tmp_path_factory.mktemp("made")
    cache: dict[tuple[str, ...], Path] = {}

    def make(config: str, *sets: str) -> Path:
        key = (config, *sets)
        if key not in cache:
            cache[key] = run_training(f"configs/{config}.yaml", ["run.total_env_steps=0", f"run.name=r{len(cache)}",
                                                                 *sets], out=root, ctx=SERIAL)
        return cache[key]
    return make


def copy_run(source: Path, to: Path, checkpoint_of: Path | None = None) -> Path:
    """A copy of the run folder ``source`` at ``to``, its last.pt replaced by ``checkpoint_of``'s when given."""
    shutil.copytree(source, to)
    if checkpoint_of is not None:
        shutil.copy(checkpoint_of / "checkpoints" / "last.pt", to / "checkpoints" / "last.pt")
    return to


def snapshot(folder: Path) -> dict[str, bytes]:
    return {name: (folder / name).read_bytes() for name in KEPT if (folder / name).exists()}


def resume(folder: Path, *sets: str, out: str | None = None) -> Path:
    return run_training(None, list(sets), out=out, ctx=JobContext(serial=True, progress=False, resume=folder))


def refused(folder: Path, match: str, *sets: str, out: str | None = None) -> str:
    """Resume ``folder`` expecting a ConfigError matching ``match``; assert the run is untouched; return the text."""
    before = snapshot(folder)
    with pytest.raises(ConfigError, match=match) as caught:
        resume(folder, *sets, out=out)
    assert snapshot(folder) == before, "a refused resume changed the run"
    return str(caught.value)


def write_tree(folder: Path, tree: Any) -> Path:
    last = folder / "checkpoints" / "last.pt"
    last.write_bytes(checkpoint_bytes(tree))
    return last


# ---- 1. resumability is a declared property of a job, checked before the folder is touched ----

def test_only_the_learner_spine_jobs_declare_that_they_resume():
    assert {name for name in JOB_MODULES if get_job(name).resumable} == RESUMABLE
    assert not Job(config_cls=dict, run=lambda cfg, folder, ctx: {}).resumable       # refusing is the default


@pytest.mark.parametrize("config", ["bc_invertedpendulum_sub20", "irl_linear_gridworld", "irl_maxent_gridworld",
                                    "irl_gcl_gridworld", "mpc_pendulum", "easy21_mc", "search_blocksworld"])
def test_resume_of_a_job_that_cannot_resume_is_refused_before_anything_is_written(config, tmp_path):
    folder = tmp_path / "run"
    (folder / "checkpoints").mkdir(parents=True)
    shutil.copy(f"configs/{config}.yaml", folder / "config.yaml")
    (folder / "metrics.csv").write_text("step,eval_return\n0,1.5\n")
    (folder / "summary.json").write_text(json.dumps({"status": "completed", "env_steps": 0}))
    (folder / "checkpoints" / "last.pt").write_bytes(b"earlier state")
    job = resolve_config(folder / "config.yaml")[1].job
    text = refused(folder, rf"job '{job}' cannot resume.*start a new run")
    assert str(folder) in text


def test_the_command_line_exits_2_for_a_bc_resume(made, tmp_path, capsys):
    folder = copy_run(made("bc_invertedpendulum_sub20", "bc.epochs=1"), tmp_path / "bc")
    before = snapshot(folder)
    assert main(["--resume", str(folder), "--serial", "--no-progress"]) == 2
    assert "job 'bc' cannot resume" in capsys.readouterr().err
    assert snapshot(folder) == before


# ---- 2. a failed resume leaves the run as it was ----

def test_a_truncated_checkpoint_with_a_new_budget_leaves_config_yaml_as_it_was(made, tmp_path):
    folder = copy_run(made("cartpole_ppo"), tmp_path / "run")
    last = folder / "checkpoints" / "last.pt"
    last.write_bytes(last.read_bytes()[:1000])
    text = refused(folder, "not a readable distirl checkpoint", "run.total_env_steps=4000")
    assert str(last) in text and "damaged" in text
    assert "4000" not in (folder / "config.yaml").read_text()


def test_a_checkpoint_of_another_env_is_refused_naming_the_file_and_the_summary_stays_completed(made, tmp_path):
    folder = copy_run(made("cartpole_ppo"), tmp_path / "run", checkpoint_of=made("ppo_pendulum"))
    text = refused(folder, "key 'weights' does not fit", "run.total_env_steps=4000")
    assert str(folder / "checkpoints" / "last.pt") in text and "expected (64, 4)" in text and "CartPole-v1" in text
    assert json.loads((folder / "summary.json").read_text())["status"] == "completed"


@pytest.mark.parametrize("sets,out,match", [
    ((), "elsewhere", "give no --out"),
    (("run.out=/srv/elsewhere",), None, "cannot change 'run.out'"),
    (("run.name=other",), None, "cannot change 'run.name'"),
    (("run={name: other}",), None, "cannot change 'run.name'"),
    (("job=trpo",), None, "cannot change 'job'"),
])
def test_out_name_and_job_cannot_change_on_resume(made, tmp_path, sets, out, match):
    folder = copy_run(made("cartpole_ppo"), tmp_path / "run")
    refused(folder, match, *sets, out=None if out is None else str(tmp_path / out))
    assert not (tmp_path / "elsewhere").exists()


def test_a_resume_the_job_itself_refuses_puts_config_yaml_back(made, tmp_path):
    folder = copy_run(made("cartpole_ppo", "eval.target_return=1"), tmp_path / "run")   # any policy scores above 1
    refused(folder, "already reached its target return", "run.total_env_steps=4000")


# ---- 3. checkpoints of another job, algorithm or schema ----

def mutate(tree: dict[str, Any], how: str) -> Any:
    if how == "foreign":
        return {"foo": 1}
    if how == "list":
        return [tree]
    out = dict(tree)
    if how == "version":
        out["version"] = "x"
    elif how == "negative":
        out["env_steps"] = -3
    elif how == "optimizer":
        out["optimizer"] = [1, 2]
    elif how == "no_trained_steps":
        del out["trained_steps"]
    elif how == "sampling":
        out["sampling"] = {"exact": True}
    elif how == "bool":
        out["episodes"] = True
    return out


@pytest.mark.parametrize("how,match", [
    ("foreign", "key 'weights' is missing"),
    ("list", "the checkpoint is list, expected a mapping"),
    ("version", "key 'version' must be an integer, got str 'x'"),
    ("negative", "key 'env_steps' must be >= 0, got -3"),
    ("optimizer", "key 'optimizer' must be a mapping, got list"),
    ("no_trained_steps", "key 'trained_steps' is missing"),
    ("sampling", "key 'sampling.samplers' is missing"),
    ("bool", "key 'episodes' must be an integer, got bool"),
])
def test_a_checkpoint_of_the_wrong_shape_is_a_config_error_naming_file_and_key(made, tmp_path, how, match):
    folder = copy_run(made("cartpole_ppo"), tmp_path / "run")
    last = folder / "checkpoints" / "last.pt"
    write_tree(folder, mutate(load_checkpoint(last.read_bytes()), how))
    text = refused(folder, match)
    assert text.startswith(f"--resume: {last}:")


@pytest.mark.parametrize("run,checkpoint,match", [
    ("gail_invertedpendulum", "ppo_inverted_pendulum", "key 'reward_learner' is missing: a checkpoint of a plain RL"),
    ("ppo_inverted_pendulum", "gail_invertedpendulum", "a checkpoint of an imitation job"),
    ("gcl_invertedpendulum", "gail_invertedpendulum", "key 'reward_learner' does not fit"),
    ("gail_invertedpendulum", "gail_invertedpendulum_sub20_absorbing", "key 'reward_learner' does not fit"),
    ("cartpole_ppo", "cartpole_reinforce", "key 'optimizer' holds the optimiser of another algorithm"),
    ("cartpole_reinforce", "cartpole_ppo", "key 'optimizer' holds the optimiser of another algorithm"),
    ("td3_pendulum", "sac_pendulum", r"not a checkpoint of an off-policy \(td3\) learner: it holds a sac"),
    ("sac_pendulum", "ppo_pendulum", r"off-policy \(sac\) learner: it is an on-policy learner's"),
])
def test_a_checkpoint_of_another_job_or_algorithm_is_refused(made, tmp_path, run, checkpoint, match):
    folder = copy_run(made(run), tmp_path / "run", checkpoint_of=made(checkpoint))
    text = refused(folder, match, "run.total_env_steps=4000")
    assert str(folder / "checkpoints" / "last.pt") in text
    assert json.loads((folder / "summary.json").read_text())["status"] == "completed"


def test_the_learner_names_the_source_and_key_of_a_foreign_checkpoint():
    _, cfg = resolve_config("configs/cartpole_ppo.yaml")
    learner = Learner(env=cfg.env, policy=cfg.policy, ppo=cfg.ppo, learner=cfg.learner)
    good = learner.state_tree()
    with pytest.raises(ValueError, match="ckpt.pt: key 'weights' is missing"):
        learner.load_state_tree({"foo": 1}, "ckpt.pt")
    with pytest.raises(ValueError, match="ckpt.pt: key 'version' must be an integer, got str 'x'"):
        learner.load_state_tree(good | {"version": "x"}, "ckpt.pt")
    with pytest.raises(ValueError, match="ckpt.pt: a checkpoint of an imitation job"):
        learner.load_state_tree(good | {"reward_learner": {}}, "ckpt.pt")
    learner.load_state_tree(good, "ckpt.pt")                      # its own state still loads


class _Planted:
    """An object whose unpickling would create ``marker``: loading a checkpoint must never run it."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, ...]:
        return Path.touch, (self.marker,)


def test_a_checkpoint_holding_objects_is_refused_without_running_them_or_advising_weights_only(made, tmp_path):
    folder = copy_run(made("cartpole_ppo"), tmp_path / "run")
    marker = tmp_path / "code-ran"
    buf = io.BytesIO()
    torch.save({"weights": _Planted(marker)}, buf)
    (folder / "checkpoints" / "last.pt").write_bytes(buf.getvalue())
    text = refused(folder, "not a distirl checkpoint")
    assert not marker.exists()
    assert "weights_only" not in text and "trust" not in text


# ---- 4. run-folder paths on the command line ----

CARTPOLE = str(Path(__file__).resolve().parent.parent / "configs" / "cartpole_ppo.yaml")


def cli(*args: str) -> tuple[int, str]:
    """``launch.py ARGS`` with no training steps: the exit code and what it printed to stderr."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main([*args, "--serial", "--no-progress", "--set", "run.total_env_steps=0"])
    return rc, err.getvalue()


@pytest.mark.parametrize("out,match", [
    ("a-file", r"--out: .*a-file cannot hold run folders: .*a-file is a file"),
    ("a-file/below", r"--out: .*a-file/below cannot hold run folders: .*a-file is a file"),
    ("/proc/distirl-x", r"--out: cannot make the run folder /proc/distirl-x/"),
    ("", "--out is empty"),
])
def test_an_out_that_cannot_hold_run_folders_is_a_config_error(tmp_path, monkeypatch, out, match):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a-file").write_text("not a folder")
    rc, err = cli("--config", CARTPOLE, "--out", out)
    assert rc == 2 and "config error" in err
    assert re.search(match, err), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]        # nothing made here


def test_an_empty_run_out_and_an_empty_config_are_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, err = cli("--config", CARTPOLE, "--set", "run.out=")
    assert rc == 2 and "--set run.out= is empty" in err
    rc, err = cli("--config", "", "--out", str(tmp_path / "runs"))
    assert rc == 2 and "--config is empty" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", ["../../x", "/srv/distirl-abs", "..", ".", "a/b", "a\\b"])
def test_run_name_must_be_a_plain_folder_name(tmp_path, name):
    out = tmp_path / "a" / "b"
    rc, err = cli("--config", CARTPOLE, "--out", str(out), "--set", f"run.name={name}")
    assert rc == 2 and f"--set run.name={name}: run.name {name!r} is not a plain folder name" in err
    assert list(tmp_path.iterdir()) == [] and not Path("/srv/distirl-abs").exists()


def test_an_empty_resume_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, err = cli("--resume", "", "--out", str(tmp_path / "runs"))
    assert rc == 2 and "--resume is empty" in err
    assert list(tmp_path.iterdir()) == []
