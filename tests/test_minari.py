"""Minari datasets as demonstrations: export/import round trip, ``imitation.demos: minari:<id>`` through the
same checks as an .npz file and into a few training steps, ``record --minari-id``, and the clear errors
(missing or malformed id, another env, NaN, the extra not installed)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from distirl.cli import main
from distirl.config import ConfigError, to_dict
from distirl.data.demos import DemoError, load_demos
from distirl.data.minari_io import load_demo_source
from distirl.envs.make import EnvConfig, spaces_of
from distirl.jobs import JobContext
from distirl.jobs.training import resolve_config, run_training

DATASET = "invertedpendulum/distirl-test-v0"
FIELDS = ("obs", "actions", "rewards", "lengths", "terminated", "truncated")
GAIL_SMOKE = ["run.total_env_steps=1", "learner.train_batch_size=256", "env.num_envs=2",
              "rollout.fragment_length=64", "eval.episodes=1", "eval.every_updates=1000"]


@pytest.fixture
def store(tmp_path, monkeypatch):
    """An empty local Minari store for this test only."""
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


@pytest.fixture
def pendulum_demos():
    """Three of the shipped InvertedPendulum-v5 expert trajectories."""
    return load_demos("data/demos/invertedpendulum-v5.npz").head(3)


@pytest.fixture
def pendulum_dataset(store, pendulum_demos):
    """``pendulum_demos`` written as the local Minari dataset DATASET."""
    from distirl.data.minari_io import to_minari

    to_minari(pendulum_demos, DATASET)
    return DATASET


def no_actors(monkeypatch):
    import distirl.actors.runner as runner

    def no_backend(*a, **k):
        raise AssertionError("an actor was started")

    monkeypatch.setattr(runner, "make_backend", no_backend)


def test_export_import_round_trip(store, pendulum_demos, pendulum_dataset):
    from distirl.data.minari_io import from_minari

    assert (store / DATASET / "data").is_dir()                       # written in the store MINARI_DATASETS_PATH names
    back = from_minari(DATASET)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(back, name), getattr(pendulum_demos, name), err_msg=name)
    assert back.env_id == "InvertedPendulum-v5" and back.source == f"minari:{DATASET}"
    assert back.meta["random_return"] == pytest.approx(pendulum_demos.meta["random_return"])
    obs_space, act_space = spaces_of(EnvConfig(id="InvertedPendulum-v5"))
    via = load_demo_source(f"minari:{DATASET}", obs_space=obs_space, act_space=act_space,
                           env_id="InvertedPendulum-v5")
    npz = load_demo_source("data/demos/invertedpendulum-v5.npz", obs_space=obs_space, act_space=act_space,
                           env_id="InvertedPendulum-v5").head(3)                # anything else is a file
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(via, name), getattr(pendulum_demos, name), err_msg=name)
        np.testing.assert_array_equal(getattr(via, name), getattr(npz, name), err_msg=name)


def test_gail_trains_from_a_minari_config(tmp_path, pendulum_dataset):
    raw = yaml.safe_load(Path("configs/gail_invertedpendulum.yaml").read_text())
    raw["imitation"]["demos"] = f"minari:{pendulum_dataset}"
    raw["imitation"]["num_trajectories"] = 0                  # all 3 of the test dataset
    config = tmp_path / "gail_minari.yaml"
    config.write_text(yaml.safe_dump(raw))
    folder = run_training(config, GAIL_SMOKE + ["run.name=gail-minari"], out=tmp_path,
                          ctx=JobContext(serial=True, progress=False))
    s = json.loads((folder / "summary.json").read_text())
    assert s["status"] == "completed" and s["demos"] == f"minari:{pendulum_dataset}"
    assert s["demo_trajectories"] == 3 and s["env_steps"] > 0
    assert s["expert_return"] == pytest.approx(1000.0)
    assert yaml.safe_load((folder / "config.yaml").read_text())["imitation"]["demos"] == f"minari:{pendulum_dataset}"


def test_bc_trains_from_a_minari_override(tmp_path, pendulum_dataset, capsys):
    rc = main(["--config", "configs/bc_hopper.yaml", "--out", str(tmp_path), "--no-progress",
               "--set", "env.id=InvertedPendulum-v5", "--set", f"imitation.demos=minari:{pendulum_dataset}",
               "--set", "imitation.num_trajectories=0", "--set", "bc.epochs=1", "--set", "eval.episodes=1",
               "--set", "run.name=bc-minari"])
    assert rc == 0, capsys.readouterr().err
    s = json.loads((tmp_path / "bc-minari" / "summary.json").read_text())
    assert s["demo_trajectories"] == 3 and s["env_id"] == "InvertedPendulum-v5" and np.isfinite(s["eval_return"])
    assert s["expert_return"] == pytest.approx(1000.0)


@pytest.mark.parametrize("demos,needles", [
    ("minari:invertedpendulum/nowhere-v0", ["'invertedpendulum/nowhere-v0'", "MINARI_DATASETS_PATH",
                                            "never downloads", "close matches: ['invertedpendulum/distirl-test-v0']"]),
    ("minari:no version", ["malformed Minari dataset id 'no version'"]),
])
def test_missing_or_malformed_id_fails_before_any_actor_starts(tmp_path, capsys, monkeypatch, pendulum_dataset,
                                                              demos, needles):
    no_actors(monkeypatch)
    rc = main(["--config", "configs/gail_invertedpendulum.yaml", "--serial", "--out", str(tmp_path),
               "--set", f"imitation.demos={demos}"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "key 'imitation.demos'" in err
    for needle in needles:
        assert needle in err, err
    assert not (tmp_path / "gail-invertedpendulum").exists()


def test_missing_id_names_the_store_even_when_it_is_empty(store):
    with pytest.raises(DemoError, match=r"not in the local store .*minari \(MINARI_DATASETS_PATH\).*has no datasets"):
        load_demo_source("minari:hopper/expert-v0")
    with pytest.raises(DemoError, match="malformed Minari dataset id ''"):
        load_demo_source("minari:")
    assert not (store / "hopper").exists()                           # nothing downloaded or created for the id


def test_dataset_of_another_env_fails_like_an_npz(pendulum_dataset):
    _, cfg = resolve_config("configs/gail_hopper.yaml", [f"imitation.demos=minari:{pendulum_dataset}"])
    from distirl.jobs.imitation import load_job_demos

    with pytest.raises(ConfigError, match=r"key 'imitation.demos': minari:invertedpendulum/distirl-test-v0: "
                                          r"field 'obs' has per-step shape \(4,\), but env Hopper-v5"):
        load_job_demos(cfg.env, cfg.imitation)


def test_same_spaces_but_another_env_id_fails(pendulum_dataset):
    from distirl.data.minari_io import from_minari

    demos = from_minari(pendulum_dataset)
    obs_space, act_space = spaces_of(EnvConfig(id="InvertedPendulum-v5"))
    with pytest.raises(DemoError, match=r"recorded on 'InvertedPendulum-v5' \(meta 'env_id'\).*'Other-v0'"):
        demos.check_spaces(obs_space, act_space, "Other-v0")
    with pytest.raises(DemoError, match="recorded on 'InvertedPendulum-v5'"):
        load_demo_source(f"minari:{pendulum_dataset}", obs_space=obs_space, act_space=act_space,
                         env_id="Other-v0")


def test_nan_in_a_minari_dataset_names_the_field(store):
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    obs = np.zeros((4, 4), np.float32)
    obs[2, 1] = np.nan
    buf = EpisodeBuffer(id=0, observations=obs, actions=np.zeros((3, 1), np.float32), rewards=[1.0, 1.0, 1.0],
                        terminations=[False, False, True], truncations=[False, False, False])
    with pytest.warns(UserWarning):
        minari.create_dataset_from_buffers("invertedpendulum/nan-v0", [buf], env="InvertedPendulum-v5",
                                           algorithm_name="test", author="test", description="NaN obs")
    with pytest.raises(DemoError, match=r"minari:invertedpendulum/nan-v0: field 'obs' contains NaN or inf at row 2"):
        load_demo_source("minari:invertedpendulum/nan-v0")


def test_without_the_extra_the_error_names_it(monkeypatch, pendulum_demos):
    monkeypatch.setitem(sys.modules, "minari", None)                  # `import minari` raises ImportError
    from distirl.data.minari_io import to_minari

    with pytest.raises(DemoError, match=r"optional extra 'minari'"):
        load_demo_source(f"minari:{DATASET}")
    with pytest.raises(DemoError, match=r"optional extra 'minari'"):
        to_minari(pendulum_demos, DATASET)
    _, cfg = resolve_config("configs/gail_invertedpendulum.yaml", [f"imitation.demos=minari:{DATASET}"])
    from distirl.jobs.imitation import load_job_demos

    with pytest.raises(ConfigError, match=r"key 'imitation.demos': .*optional extra 'minari'"):
        load_job_demos(cfg.env, cfg.imitation)


def tiny_checkpoint(tmp_path: Path) -> Path:
    """A fresh InvertedPendulum policy saved as runs/<name>/checkpoints/last.pt with its config.yaml."""
    from distirl.rl.learner import Learner

    _, cfg = resolve_config("configs/default.yaml", ["policy.hidden=[8]"])
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    learner = Learner(env=cfg.env, policy=cfg.policy, ppo=cfg.ppo, learner=cfg.learner)
    (run / "checkpoints" / "last.pt").write_bytes(learner.state())
    return run / "checkpoints" / "last.pt"


def test_record_writes_a_minari_dataset(tmp_path, store, capsys):
    ckpt = str(tiny_checkpoint(tmp_path))
    assert main(["record", "--checkpoint", ckpt, "--episodes", "2", "--minari-id", "invertedpendulum/rec-v0"]) == 0
    out = capsys.readouterr().out
    assert "minari:invertedpendulum/rec-v0" in out and str(store / "invertedpendulum" / "rec-v0") in out
    demos = load_demo_source("minari:invertedpendulum/rec-v0")
    assert demos.num_trajectories == 2 and demos.env_id == "InvertedPendulum-v5"
    npz = tmp_path / "rec.npz"                                        # both at once hold the same episodes
    assert main(["record", "--checkpoint", ckpt, "--episodes", "2", "--out", str(npz),
                 "--minari-id", "invertedpendulum/rec-v1"]) == 0
    a, b = load_demos(npz), load_demo_source("minari:invertedpendulum/rec-v1")
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert "--minari-id invertedpendulum/rec-v1" in a.meta["command"]
    capsys.readouterr()
    assert main(["record", "--checkpoint", ckpt, "--episodes", "1", "--minari-id", "invertedpendulum/rec-v0"]) == 2
    assert "already exists" in capsys.readouterr().err                # Minari never overwrites; checked first
    assert main(["record", "--checkpoint", ckpt, "--episodes", "1"]) == 2
    assert "--out FILE.npz, --minari-id ID or both" in capsys.readouterr().err
