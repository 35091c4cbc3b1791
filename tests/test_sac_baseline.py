"""bench.sac_baseline's saved state: Stable-Baselines3's SAC goes on from it as it would have without a stop."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402

from bench import sac_baseline  # noqa: E402
from distirl.config import ConfigError  # noqa: E402
from distirl.jobs.training import resolve_config  # noqa: E402

CONFIG = """job: sac
run: {{name: sb3-tiny, total_env_steps: {total}, checkpoint_every: 2, out: {out}}}
env: {{id: Pendulum-v1, num_envs: 1}}
learner: {{algorithm: sac, train_batch_size: 50}}
policy: {{hidden: [16, 16], activation: relu}}
sac: {{learning_starts: 60, batch_size: 32, buffer_size: 1000, lr: 0.001}}
eval: {{every_updates: 2, episodes: 1}}
workers: {{num_workers: 1}}
"""


def write_config(tmp_path: Path, total: int) -> str:
    path = tmp_path / f"sb3-{total}.yaml"
    path.write_text(CONFIG.format(total=total, out=tmp_path / "runs"))
    return str(path)


def one_step(model) -> dict[str, torch.Tensor]:
    """One gradient step from fixed random streams; the weights after it."""
    from stable_baselines3.common.logger import configure

    model._logger = configure(None, [])
    torch.manual_seed(0)
    np.random.seed(0)
    model.train(gradient_steps=1, batch_size=32)
    return {k: v.clone() for k, v in model.policy.state_dict().items()}


def test_saved_state_restores_weights_optimisers_temperature_and_buffer(tmp_path: Path) -> None:
    _, cfg = resolve_config(write_config(tmp_path, 200))
    model = sac_baseline.make_model(cfg, seed=0)
    model.learn(total_timesteps=130)
    sac_baseline.save_state(model, tmp_path, wall_s=1.5)
    other = sac_baseline.make_model(cfg, seed=1)
    assert sac_baseline.load_state(other, tmp_path) == (130, 1.5)
    assert other.num_timesteps == 130 and other._n_updates == model._n_updates > 0
    for name in sac_baseline.BUFFER_FIELDS:
        np.testing.assert_array_equal(getattr(other.replay_buffer, name), getattr(model.replay_buffer, name))
    assert other.replay_buffer.pos == 130 and not other.replay_buffer.full
    assert float(other.log_ent_coef.detach()) == float(model.log_ent_coef.detach())
    after, expected = one_step(other), one_step(model)             # Adam's moments and the temperature take part
    for key, value in expected.items():
        torch.testing.assert_close(after[key], value, rtol=0, atol=0)


def test_resume_goes_on_from_the_newest_state_and_keeps_the_curve(tmp_path: Path) -> None:
    sac_baseline.run(write_config(tmp_path, 200), seed=0, target=0.0)
    folder = tmp_path / "runs" / "sb3-tiny-sb3-s0"
    assert sorted(p.name for p in folder.glob("state-*.pt")) == ["state-200.pt"]
    with open(folder / "curve.csv", "a") as fh:                 # a row written after the last save is dropped
        fh.write("250,1.0,9.0\n")
    summary = sac_baseline.run(write_config(tmp_path, 300), seed=0, target=0.0, resume=True)
    with open(folder / "curve.csv", newline="") as fh:
        assert [int(r["env_steps"]) for r in csv.DictReader(fh)] == [100, 200, 300]
    assert summary["env_steps"] == 300 and sorted(p.name for p in folder.glob("replay-*")) == ["replay-300.npz"]


def test_resume_without_a_saved_state_names_the_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="latest.json does not exist"):
        sac_baseline.run(write_config(tmp_path, 200), seed=3, target=0.0, resume=True)
    folder = tmp_path / "runs" / "sb3-tiny-sb3-s3"
    (folder / "latest.json").write_text('{"steps": 100}')
    with pytest.raises(ConfigError, match="does not hold a step count"):
        sac_baseline.run(write_config(tmp_path, 200), seed=3, target=0.0, resume=True)
    (folder / "latest.json").write_text('{"step": 100}')
    with pytest.raises(ConfigError, match="state-100.pt does not exist"):
        sac_baseline.run(write_config(tmp_path, 200), seed=3, target=0.0, resume=True)
