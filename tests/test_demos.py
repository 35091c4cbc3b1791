"""Demonstration files: round trip, validation naming file and field, the shipped files, the
imitation library's two layouts, recording from a checkpoint, and bad input before actors start."""
from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

from distirl.cli import main
from distirl.config import ConfigError, to_dict
from distirl.data.demos import DemoError, from_trajectories, load_demos, save_demos
from distirl.data.imitation_io import read_imitation
from distirl.envs.make import EnvConfig, spaces_of
from distirl.jobs.training import resolve_config

SHIPPED = {"hopper-v5.npz": "Hopper-v5", "invertedpendulum-v5.npz": "InvertedPendulum-v5",
           "halfcheetah-v5.npz": "HalfCheetah-v5", "pendulum-v1.npz": "Pendulum-v1"}


def synthetic(lengths=(3, 1, 5), obs_dim=4, act_dim=2, seed=0):
    rng = np.random.default_rng(seed)
    trajs = [{"obs": rng.normal(size=(t + 1, obs_dim)).astype(np.float32),
              "actions": rng.normal(size=(t, act_dim)).astype(np.float32),
              "rewards": rng.normal(size=t).astype(np.float32), "terminated": i % 2 == 0, "truncated": i % 2 == 1}
             for i, t in enumerate(lengths)]
    return trajs, from_trajectories(trajs, meta={"env_id": "X-v0"}, source="synthetic")


def test_round_trip_and_transitions_match_a_per_trajectory_loop(tmp_path):
    trajs, demos = synthetic()
    loaded = load_demos(save_demos(demos, tmp_path / "d.npz"))
    for name in ("obs", "actions", "rewards", "lengths", "terminated", "truncated"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(demos, name))
    assert loaded.meta["env_id"] == "X-v0" and loaded.meta["format_version"] == 1
    np.testing.assert_allclose(loaded.returns(), [t["rewards"].sum() for t in trajs], rtol=1e-6)
    obs, act, nxt, done = [], [], [], []
    for t in trajs:
        n = len(t["actions"])
        obs += list(t["obs"][:-1])
        nxt += list(t["obs"][1:])
        act += list(t["actions"])
        done += [False] * (n - 1) + [t["terminated"]]
    tr = loaded.transitions()
    np.testing.assert_array_equal(tr.obs, np.array(obs))
    np.testing.assert_array_equal(tr.next_obs, np.array(nxt))
    np.testing.assert_array_equal(tr.actions, np.array(act))
    np.testing.assert_array_equal(tr.done, np.array(done))
    head = loaded.head(2)
    assert head.num_trajectories == 2 and head.num_transitions == 4
    assert head.meta["expert_return"] == pytest.approx(float(loaded.returns()[:2].mean()))


def write_npz(path: Path, **arrays):
    np.savez(path, **arrays)
    return path


def fields(demos):
    return dict(obs=demos.obs, actions=demos.actions, rewards=demos.rewards, lengths=demos.lengths,
                terminated=demos.terminated, truncated=demos.truncated,
                meta=np.array(json.dumps({"format_version": 1})))


def test_bad_files_name_file_and_field(tmp_path):
    _, demos = synthetic()
    f = fields(demos)
    missing = write_npz(tmp_path / "missing.npz", **{k: v for k, v in f.items() if k != "rewards"})
    with pytest.raises(DemoError, match=r"missing\.npz.*'rewards'"):
        load_demos(missing)
    obs = f["obs"].copy()
    obs[6, 2] = np.nan
    with pytest.raises(DemoError, match=r"nan\.npz: field 'obs' contains NaN or inf at row 6"):
        load_demos(write_npz(tmp_path / "nan.npz", **dict(f, obs=obs)))
    empty = dict(f, obs=np.zeros((0, 4), np.float32), actions=np.zeros((0, 2), np.float32),
                 rewards=np.zeros(0, np.float32), lengths=np.zeros(0, np.int64),
                 terminated=np.zeros(0, bool), truncated=np.zeros(0, bool))
    with pytest.raises(DemoError, match=r"empty\.npz: field 'lengths' is empty"):
        load_demos(write_npz(tmp_path / "empty.npz", **empty))
    with pytest.raises(DemoError, match=r"short\.npz: field 'obs' has shape"):
        load_demos(write_npz(tmp_path / "short.npz", **dict(f, obs=f["obs"][:-1])))
    with pytest.raises(DemoError, match="not found"):
        load_demos(tmp_path / "nope.npz")


@pytest.mark.parametrize("name,env_id", sorted(SHIPPED.items()))
def test_shipped_demonstrations_load_against_their_env(name, env_id):
    path = Path("data/demos") / name
    assert path.stat().st_size < 8 * 2**20
    obs_space, act_space = spaces_of(EnvConfig(id=env_id))
    demos = load_demos(path, obs_space=obs_space, act_space=act_space, env_id=env_id)
    assert demos.num_trajectories == 25 and demos.env_id == env_id
    assert demos.meta["expert_return"] == pytest.approx(float(demos.returns().mean()), rel=1e-6)
    assert demos.meta["expert_return"] > demos.meta["random_return"]
    assert "launch.py record" in demos.meta["command"]
    assert np.all(np.abs(demos.actions) <= act_space.high + 1e-6)


def test_mismatched_spaces_name_the_field():
    hopper = load_demos("data/demos/hopper-v5.npz")
    pend = gym.make("InvertedPendulum-v5")
    with pytest.raises(DemoError, match=r"hopper-v5\.npz: field 'obs' has per-step shape \(11,\)"):
        hopper.check_spaces(pend.observation_space, pend.action_space)
    with pytest.raises(DemoError, match="meta 'env_id'"):
        hopper.check_spaces(gym.make("Hopper-v5").observation_space, gym.make("Hopper-v5").action_space, "Hopper-v4")


def test_imitation_npz_layout(tmp_path):
    trajs, _ = synthetic(lengths=(2, 4, 3))
    lengths = [len(t["actions"]) for t in trajs]
    infos = np.empty(sum(lengths), dtype=object)
    infos[:] = [{}] * sum(lengths)
    path = write_npz(tmp_path / "imit.npz", obs=np.concatenate([t["obs"] for t in trajs]),
                     acts=np.concatenate([t["actions"] for t in trajs]), infos=infos,
                     terminal=np.array([t["terminated"] for t in trajs]), indices=np.cumsum(lengths[:-1]),
                     rews=np.concatenate([t["rewards"] for t in trajs]))
    demos = read_imitation(path, env_id="X-v0")
    np.testing.assert_array_equal(demos.lengths, lengths)
    for k, t in enumerate(trajs):
        s = sum(lengths[:k]) + k
        np.testing.assert_array_equal(demos.obs[s:s + lengths[k] + 1], t["obs"])
    np.testing.assert_array_equal(demos.terminated, [t["terminated"] for t in trajs])
    np.testing.assert_array_equal(demos.truncated, [not t["terminated"] for t in trajs])
    np.testing.assert_allclose(demos.returns(), [t["rewards"].sum() for t in trajs], rtol=1e-6)


def test_imitation_datasets_folder_layout(tmp_path):
    import pyarrow as pa

    trajs, _ = synthetic(lengths=(2, 3))
    table = pa.table({"obs": [t["obs"].tolist() for t in trajs], "acts": [t["actions"].tolist() for t in trajs],
                      "infos": [["{}"] * len(t["actions"]) for t in trajs],
                      "terminal": [t["terminated"] for t in trajs], "rews": [t["rewards"].tolist() for t in trajs]})
    folder = tmp_path / "ds"
    folder.mkdir()
    with pa.OSFile(str(folder / "data-00000-of-00001.arrow"), "wb") as sink, pa.ipc.new_stream(sink, table.schema) as w:
        w.write_table(table)
    (folder / "state.json").write_text(json.dumps({"_data_files": [{"filename": "data-00000-of-00001.arrow"}]}))
    demos = read_imitation(folder)
    np.testing.assert_array_equal(demos.lengths, [2, 3])
    np.testing.assert_allclose(demos.obs[:3], trajs[0]["obs"], rtol=1e-6)
    np.testing.assert_allclose(demos.actions[2:], trajs[1]["actions"], rtol=1e-6)


def tiny_run(tmp_path: Path, hidden) -> Path:
    """A run folder with config.yaml and a checkpoint of an untrained InvertedPendulum policy."""
    from distirl.rl.learner import Learner

    _, cfg = resolve_config("configs/default.yaml", [f"policy.hidden={list(hidden)}"])
    run = tmp_path / f"run{hidden[0]}"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    learner = Learner(env=cfg.env, policy=cfg.policy, ppo=cfg.ppo, learner=cfg.learner)
    (run / "checkpoints" / "last.pt").write_bytes(learner.state())
    return run


def test_record_from_checkpoint_and_architecture_mismatch(tmp_path):
    run = tiny_run(tmp_path, (8,))
    out = tmp_path / "rec.npz"
    assert main(["record", "--checkpoint", str(run / "checkpoints/last.pt"), "--episodes", "3", "--out", str(out)]) == 0
    demos = load_demos(out)
    assert demos.num_trajectories == 3 and demos.env_id == "InvertedPendulum-v5"
    assert "--episodes 3" in demos.meta["command"] and demos.meta["deterministic"] is True
    other = tiny_run(tmp_path, (16,))
    (run / "config.yaml").write_text((other / "config.yaml").read_text())   # config says 16 wide, weights are 8
    from distirl.jobs.imitation import record

    with pytest.raises(ConfigError, match="another architecture"):
        record(run / "checkpoints/last.pt", episodes=1, out=out)


def test_record_from_a_sac_checkpoint_uses_its_squashed_actor(tmp_path):
    """A SAC run's checkpoint records with its tanh-squashed actor: the recorded actions are that actor's mean."""
    from distirl.rl.offpolicy import OffPolicyLearner

    _, cfg = resolve_config("configs/sac_pendulum.yaml", ["policy.hidden=[8]"])
    run = tmp_path / "sac"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    learner = OffPolicyLearner(env=cfg.env, policy=cfg.policy, sac=cfg.sac, learner=cfg.learner)
    (run / "checkpoints" / "last.pt").write_bytes(learner.state())
    out = tmp_path / "rec.npz"
    assert main(["record", "--checkpoint", str(run / "checkpoints/last.pt"), "--episodes", "2", "--out", str(out)]) == 0
    demos = load_demos(out)
    assert demos.num_trajectories == 2 and demos.env_id == "Pendulum-v1"
    t = demos.transitions()
    want, _, _ = learner.policy.act(t.obs[:5], deterministic=True)
    np.testing.assert_allclose(t.actions[:5], want, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("override,needle", [
    ("imitation.demos=data/demos/hopper-v5.npz", "field 'obs' has per-step shape (11,)"),
    ("imitation.demos=data/demos/none.npz", "demonstration file not found"),
    ("imitation.init_checkpoint=CKPT", "another architecture"),
])
def test_bad_input_fails_before_any_actor_starts(tmp_path, capsys, monkeypatch, override, needle):
    import distirl.actors.runner as runner

    def no_backend(*a, **k):
        raise AssertionError("an actor was started")

    monkeypatch.setattr(runner, "make_backend", no_backend)
    override = override.replace("CKPT", str(tiny_run(tmp_path, (16,)) / "checkpoints/last.pt"))
    rc = main(["--config", "configs/gail_invertedpendulum.yaml", "--serial", "--out", str(tmp_path),
               "--set", override])
    assert rc == 2
    err = capsys.readouterr().err
    assert needle in err and ("imitation" in err or "checkpoint" in err)
    assert not (tmp_path / "gail-invertedpendulum").exists()          # no half-made run folder left behind

