"""Bad user input around demonstrations, recording and env construction: each fails with a ConfigError (or the
loader's DemoError / MDPError, which the jobs turn into one) naming the file and the field or key, before any run
folder is left behind looking like a result."""
from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from distirl.cli import main
from distirl.config import ConfigError, to_dict
from distirl.data.demos import DemoError, from_trajectories, load_demos, save_demos
from distirl.envs.tabular_mdp import MDPError
from distirl.jobs.training import resolve_config

PENDULUM = "data/demos/pendulum-v1.npz"


def synthetic(lengths=(3, 1, 5), obs_dim=4, act_dim=2, seed=0):
    rng = np.random.default_rng(seed)
    trajs = [{"obs": rng.normal(size=(t + 1, obs_dim)).astype(np.float32),
              "actions": rng.uniform(-1, 1, size=(t, act_dim)).astype(np.float32),
              "rewards": rng.normal(size=t).astype(np.float32), "terminated": False, "truncated": True}
             for t in lengths]
    return from_trajectories(trajs, meta={"env_id": "X-v0"}, source="synthetic")


def fields(demos, meta=None):
    return dict(obs=demos.obs, actions=demos.actions, rewards=demos.rewards, lengths=demos.lengths,
                terminated=demos.terminated, truncated=demos.truncated,
                meta=np.array(json.dumps({"format_version": 1} if meta is None else meta)))


# -- 1. unreadable files and malformed meta -------------------------------------------------------------------------

def test_unreadable_files_name_the_file(tmp_path):
    good = save_demos(synthetic(), tmp_path / "good.npz").read_bytes()
    (tmp_path / "trunc.npz").write_bytes(good[:len(good) // 2])
    (tmp_path / "empty.npz").write_bytes(b"")
    np.save(tmp_path / "arr.npy", np.arange(3))
    (tmp_path / "arr.npy").rename(tmp_path / "renamed.npz")
    (tmp_path / "text.npz").write_text("obs,actions\n1,2\n")
    corrupt = bytearray(good)
    corrupt[len(corrupt) // 3: len(corrupt) // 3 + 64] = b"\xff" * 64        # inside a member's data
    (tmp_path / "corrupt.npz").write_bytes(bytes(corrupt))
    for name in ("trunc", "empty", "renamed", "text", "corrupt"):
        with pytest.raises(DemoError, match=rf"{name}\.npz: not a demonstrations \.npz") as info:
            load_demos(tmp_path / f"{name}.npz")
        assert "unsafely" not in str(info.value) and "allow_pickle" not in str(info.value)


def test_a_zip_without_npy_members_names_the_file(tmp_path):
    with zipfile.ZipFile(tmp_path / "zip.npz", "w") as z:
        z.writestr("readme.txt", "hello")
    with pytest.raises(DemoError, match=r"zip\.npz: missing field 'obs'"):
        load_demos(tmp_path / "zip.npz")


@pytest.mark.parametrize("meta,needle", [
    ([1, 2], "field 'meta' must be a JSON object, got list"),
    (3.5, "field 'meta' must be a JSON object, got float"),
    ({"format_version": 1, "random_return": "abc"}, "meta 'random_return' must be a finite number, got 'abc'"),
    ({"format_version": 1, "expert_return": True}, "meta 'expert_return' must be a finite number, got True"),
    ({"format_version": 1, "env_id": 7}, "meta 'env_id' must be a string, got 7"),
])
def test_malformed_meta_fails_at_load(tmp_path, meta, needle):
    np.savez(tmp_path / "m.npz", **fields(synthetic(), meta))
    with pytest.raises(DemoError, match=r"m\.npz: ") as info:
        load_demos(tmp_path / "m.npz")
    assert needle in str(info.value)


# -- 2. actions outside the action space, absurd observations -------------------------------------------------------

def pendulum_fields(**change):
    demos = load_demos(PENDULUM)
    f = fields(demos, dict(demos.meta))
    return {k: change.get(k, v) for k, v in f.items()}, demos


def test_actions_outside_the_bounds_name_the_field_and_trajectory(tmp_path):
    import gymnasium as gym

    env = gym.make("Pendulum-v1")
    demos = load_demos(PENDULUM)
    first = int(demos.lengths[0])
    acts = demos.actions.copy()
    acts[first + 3, 0] = 1e30                                       # trajectory 1, step 3
    np.savez(tmp_path / "big.npz", **dict(fields(demos, dict(demos.meta)), actions=acts))
    with pytest.raises(DemoError, match=r"big\.npz: field 'actions' .*1e\+30.* row .*trajectory 1, step 3\)"):
        load_demos(tmp_path / "big.npz", obs_space=env.observation_space, act_space=env.action_space)
    acts = demos.actions.copy()
    acts[:] = np.float32(2.0) + np.float32(1e-6)                     # the bound, within the tolerance
    ok = dict(fields(demos, dict(demos.meta)), actions=acts)
    np.savez(tmp_path / "edge.npz", **ok)
    load_demos(tmp_path / "edge.npz", obs_space=env.observation_space, act_space=env.action_space)


def test_huge_observations_name_the_field_and_trajectory(tmp_path):
    demos = load_demos(PENDULUM)
    obs = demos.obs.copy()
    row = int(demos.lengths[0]) + 1 + int(demos.lengths[1]) + 1 + 2   # trajectory 2, observation 2
    obs[row, 1] = -1e30
    np.savez(tmp_path / "huge.npz", **dict(fields(demos, dict(demos.meta)), obs=obs))
    with pytest.raises(DemoError, match=r"huge\.npz: field 'obs' .*-1e\+30.*trajectory 2, step 2\)"):
        load_demos(tmp_path / "huge.npz")


def test_bc_with_out_of_bounds_actions_stops_before_a_run_folder(tmp_path, capsys):
    demos = load_demos(PENDULUM)
    acts = demos.actions.copy()
    acts[5] = 1e30
    np.savez(tmp_path / "big.npz", **dict(fields(demos, dict(demos.meta)), actions=acts))
    rc = main(["--config", "configs/bc_invertedpendulum_sub20.yaml", "--out", str(tmp_path / "runs"),
               "--set", "env.id=Pendulum-v1", "--set", f"imitation.demos={tmp_path / 'big.npz'}"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "imitation.demos" in err and "big.npz: field 'actions'" in err and "trajectory 0" in err
    assert not (tmp_path / "runs" / "bc-invertedpendulum-sub20").exists()


# -- 3. imitation.num_trajectories and imitation.subsample ----------------------------------------------------------

@pytest.mark.parametrize("override,needles", [
    ("imitation.num_trajectories=1000", ["imitation.num_trajectories", "1000", "25 trajectories", "pendulum-v1.npz"]),
    ("imitation.subsample=100000", ["imitation.subsample", "100000", "expert transitions"]),
])
def test_bad_counts_stop_before_a_run_folder(tmp_path, capsys, override, needles):
    rc = main(["--config", "configs/bc_invertedpendulum_sub20.yaml", "--out", str(tmp_path / "runs"),
               "--set", "env.id=Pendulum-v1", "--set", f"imitation.demos={PENDULUM}",
               "--set", "imitation.num_trajectories=0", "--set", override])
    assert rc == 2
    err = capsys.readouterr().err
    assert all(n in err for n in needles), err
    assert not (tmp_path / "runs" / "bc-invertedpendulum-sub20").exists()


def test_subsample_keeping_one_transition_per_trajectory_passes():
    from distirl.envs.make import EnvConfig
    from distirl.jobs.imitation import ImitationConfig, expert_transitions, load_job_demos

    demos = load_job_demos(EnvConfig(id="Pendulum-v1"), ImitationConfig(demos=PENDULUM, num_trajectories=4))
    assert len(expert_transitions(demos, ImitationConfig(subsample=200), seed=0)) == 4   # T = 200: one each
    with pytest.raises(ConfigError, match="imitation.subsample"):
        expert_transitions(demos, ImitationConfig(subsample=201 * 200), seed=0)


# -- 4. record: missing checkpoint, --out under a file ---------------------------------------------------------------

def test_record_missing_checkpoint_says_so(tmp_path, capsys):
    missing = tmp_path / "last.pt"
    rc = main(["record", "--checkpoint", str(missing), "--episodes", "1", "--out", str(tmp_path / "d.npz")])
    assert rc == 2
    err = capsys.readouterr().err
    assert f"--checkpoint {missing}" in err and "does not exist" in err and "config.yaml" not in err


def tiny_run(tmp_path: Path) -> Path:
    from distirl.rl.learner import Learner

    _, cfg = resolve_config("configs/default.yaml", ["policy.hidden=[8]"])
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    (run / "checkpoints" / "last.pt").write_bytes(Learner(env=cfg.env, policy=cfg.policy, ppo=cfg.ppo,
                                                          learner=cfg.learner).state())
    return run / "checkpoints" / "last.pt"


@pytest.mark.parametrize("out", ["afile/d.npz", "afile/deeper/d.npz", "adir"])
def test_record_out_under_a_file_fails_before_recording(tmp_path, capsys, monkeypatch, out):
    import distirl.jobs.imitation as imitation

    def no_recording(*a, **k):
        raise AssertionError("recorded before checking --out")

    monkeypatch.setattr(imitation, "record_demos", no_recording)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    ckpt = tiny_run(tmp_path)
    rc = main(["record", "--checkpoint", str(ckpt), "--episodes", "1", "--out", str(tmp_path / out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert f"--out {tmp_path / out}" in err


# -- 5. MountainCar demonstration files --------------------------------------------------------------------------------

def test_mountaincar_loader_rejects_unreadable_and_incomplete_files(tmp_path):
    from distirl.envs import mountaincar as mc

    (tmp_path / "text.npz").write_text("a b c\n")
    np.savez(tmp_path / "obj.npz", demos=np.array([{}], dtype=object), lengths=np.zeros(1), returns=np.zeros(1))
    good = dict(np.load("data/demos/mountaincar_expert.npz"))
    np.savez(tmp_path / "noret.npz", **{k: v for k, v in good.items() if k != "returns"})
    np.savez(tmp_path / "floatlen.npz", **dict(good, lengths=good["lengths"] + 0.5))
    np.savez(tmp_path / "shortret.npz", **dict(good, returns=good["returns"][:3]))
    cases = {"text": "not a MountainCar demonstrations .npz", "obj": "not a MountainCar demonstrations .npz",
             "noret": "missing array 'returns'", "floatlen": "array 'lengths'", "shortret": "array 'returns'"}
    for name, needle in cases.items():
        with pytest.raises(MDPError, match=rf"{name}\.npz") as info:
            mc.load_expert_file(tmp_path / f"{name}.npz")
        assert needle in str(info.value) and "unsafely" not in str(info.value)
    demos, lengths, returns = mc.load_expert_file("data/demos/mountaincar_expert.npz")
    assert demos.shape == mc.DEMO_SHAPE and returns.shape == lengths.shape == (mc.DEMO_SHAPE[0],)


def test_mountaincar_file_without_returns_fails_before_the_model_is_estimated(tmp_path, capsys, monkeypatch):
    from distirl.envs import mountaincar as mc

    def no_model(*a, **k):
        raise AssertionError("estimated the model before checking the demonstrations")

    monkeypatch.setattr(mc, "sample_cell_transitions", no_model)
    good = dict(np.load("data/demos/mountaincar_expert.npz"))
    np.savez(tmp_path / "noret.npz", **{k: v for k, v in good.items() if k != "returns"})
    rc = main(["--config", "configs/irl_maxent_mountaincar.yaml", "--serial", "--out", str(tmp_path / "runs"),
               "--set", f"mountaincar.demos_path={tmp_path / 'noret.npz'}"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "noret.npz" in err and "'returns'" in err
    assert not (tmp_path / "runs" / "irl_maxent_mountaincar").exists()


# -- 6. env.kwargs and env.max_episode_steps ------------------------------------------------------------------------

@pytest.mark.parametrize("config,override,needle", [
    ("configs/default.yaml", "env.kwargs={bogus: 1}", "env.kwargs"),
    ("configs/trpo_qube.yaml", "env.kwargs={fs: -1}", "env.kwargs"),
    ("configs/default.yaml", "env.max_episode_steps=-5", "env.max_episode_steps must be >= 1"),
])
def test_bad_env_settings_fail_at_config_time(tmp_path, capsys, config, override, needle):
    with pytest.raises(ConfigError) as info:
        resolve_config(config, [override])
    assert needle in str(info.value) and config in str(info.value)
    rc = main(["--config", config, "--serial", "--out", str(tmp_path), "--set", override])
    assert rc == 2 and needle in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_good_env_kwargs_are_checked_once(monkeypatch):
    import gymnasium as gym

    import distirl.envs.make as make

    made = []
    real = gym.make

    def counting(*a, **k):
        made.append(a[0])
        return real(*a, **k)

    monkeypatch.setattr(make.gym, "make", counting)
    for _ in range(3):
        _, cfg = resolve_config("configs/trpo_qube.yaml", ["env.kwargs={fs: 400, fs_ctrl: 100}"])
    assert cfg.env.kwargs == {"fs": 400, "fs_ctrl": 100} and made == ["distirl/Qube-v0"]
    made.clear()
    resolve_config("configs/default.yaml", ["env.max_episode_steps=50"])
    assert made == []                                     # no kwargs: nothing constructed at config time


def test_the_default_count_takes_what_a_smaller_file_has_but_an_explicit_one_is_checked(tmp_path):
    from distirl.envs.make import EnvConfig
    from distirl.jobs.imitation import ImitationConfig, load_job_demos

    small = save_demos(load_demos(PENDULUM).head(3), tmp_path / "three.npz")
    env = EnvConfig(id="Pendulum-v1")
    assert load_job_demos(env, ImitationConfig(demos=str(small))).num_trajectories == 3     # default 25: up to 25
    with pytest.raises(ConfigError, match=r"key 'imitation.num_trajectories': 4 .*three\.npz.* has 3 trajectories"):
        load_job_demos(env, ImitationConfig(demos=str(small), num_trajectories=4))
