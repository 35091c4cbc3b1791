"""learner.device: names checked, ``auto`` and ``cuda`` resolved against this torch and this cluster, a clear error
where no GPU can be had; on a machine with a GPU, a GPU learner takes the CPU learner's steps and its checkpoints
load on the CPU."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

import distirl.actors.cluster as cluster
from distirl.cli import main
from distirl.config import ConfigError
from distirl.data.demos import Transitions
from distirl.envs.make import EnvConfig
from distirl.jobs.training import resolve_config
from distirl.nets.device import check_device_name, resolve_device, wants_gpu
from distirl.nets.policy import PolicyConfig
from distirl.rl.learner import Learner, LearnerConfig
from distirl.rl.offpolicy import OffPolicyLearner
from distirl.rl.ppo import PPOConfig
from distirl.rl.rollout import RolloutConfig, Sampler
from distirl.rl.sac import SACConfig

needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="no GPU on this machine")


@pytest.mark.parametrize("name", ["auto", "cpu", "cuda", "cuda:1"])
def test_device_names_accepted(name):
    check_device_name(name)
    assert wants_gpu(name) == name.startswith("cuda")


@pytest.mark.parametrize("name", ["gpu", "cuda:x", "CPU", ""])
def test_unknown_device_names_the_key(name):
    with pytest.raises(ValueError, match="learner.device"):
        check_device_name(name)


def test_a_bad_device_in_a_config_is_a_config_error_naming_the_key(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("job: ppo\nlearner:\n  device: gpu\n")
    with pytest.raises(ConfigError, match="learner.device"):
        resolve_config(p)


def test_auto_is_the_cpu_without_a_gpu_and_cuda_says_why(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    assert resolve_device("cpu") == torch.device("cpu")
    monkeypatch.setattr(torch.version, "cuda", None)
    with pytest.raises(ValueError, match="learner.device: cuda.*CPU build"):
        resolve_device("cuda")
    monkeypatch.setattr(torch.version, "cuda", "12.6")
    with pytest.raises(ValueError, match="no GPU is visible"):
        resolve_device("cuda:0")


def test_auto_picks_a_visible_gpu_and_a_missing_index_is_an_error(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert resolve_device("auto") == torch.device("cuda")
    assert resolve_device("cuda:0") == torch.device("cuda:0")
    with pytest.raises(ValueError, match="sees 1 GPU"):
        resolve_device("cuda:3")


def test_a_serial_run_asking_for_cuda_without_one_fails_before_the_run_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    p = tmp_path / "c.yaml"
    p.write_text("job: ppo\nenv:\n  id: CartPole-v1\nlearner:\n  device: cuda\n")
    assert main(["--config", str(p), "--serial", "--out", str(tmp_path / "runs")]) == 2
    assert "learner.device: cuda" in capsys.readouterr().err
    assert not any((tmp_path / "runs").glob("*/summary.json"))


def test_ray_learners_ask_for_a_gpu_only_where_the_cluster_has_one_each(monkeypatch):
    gpus = {"GPU": 0.0}
    monkeypatch.setattr(cluster.ray, "cluster_resources", lambda: dict(gpus))
    assert cluster.learner_gpus("cpu", 1, in_trial=False) == 0
    assert cluster.learner_gpus("auto", 1, in_trial=False) == 0
    with pytest.raises(ConfigError, match="has 0 GPUs"):
        cluster.learner_gpus("cuda", 1, in_trial=False)
    gpus["GPU"] = 1.0
    assert cluster.learner_gpus("auto", 1, in_trial=False) == 1
    assert cluster.learner_gpus("auto", 2, in_trial=False) == 0      # not one for each learner
    with pytest.raises(ConfigError, match="each of 2 learner"):
        cluster.learner_gpus("cuda", 2, in_trial=False)
    assert cluster.learner_gpus("auto", 1, in_trial=True) == 0       # trials reserve CPUs only
    with pytest.raises(ConfigError, match="sweep trial"):
        cluster.learner_gpus("cuda", 1, in_trial=True)


# --- on a GPU machine: the same steps as on the CPU ---------------------------------------------------------------

def _fragments(env: EnvConfig, policy: PolicyConfig, n: int, kind: str = "gaussian") -> list:
    sampler = Sampler(env=env, policy=policy, rollout=RolloutConfig(fragment_length=64), actor_id=0, seed=3,
                      kind=kind)
    try:
        return [sampler.sample() for _ in range(n)]
    finally:
        sampler.close()


def _gail_factory(expert: Transitions):
    from distirl.irl.adversarial import AdversarialConfig
    from distirl.irl.gail import GAIL, GAILConfig

    return lambda: GAIL(obs_dim=expert.obs.shape[1], act_dim=expert.actions.shape[1], config=GAILConfig(
        minibatch_size=64), expert=expert, schedule=AdversarialConfig(disc_updates=2), seed=0)


@needs_cuda
def test_a_gpu_learner_takes_the_cpu_learners_ppo_and_gail_steps():
    env, policy = EnvConfig(id="Pendulum-v1", num_envs=2), PolicyConfig(hidden=(32, 32))
    frags = _fragments(env, policy, 4)
    expert_frags = _fragments(env, policy, 2)
    expert = Transitions(obs=np.concatenate([f.obs.reshape(-1, 3) for f in expert_frags]),
                         actions=np.concatenate([f.actions.reshape(-1, 1) for f in expert_frags]),
                         next_obs=np.concatenate([f.next_obs.reshape(-1, 3) for f in expert_frags]),
                         done=np.zeros(sum(f.num_steps for f in expert_frags), bool))
    learners = {}
    for device in ("cpu", "cuda"):
        cfg = LearnerConfig(train_batch_size=256, max_policy_lag=10, device=device)
        learner = Learner(env=env, policy=policy, ppo=PPOConfig(epochs=2, minibatch_size=64), learner=cfg,
                          reward_learner=_gail_factory(expert))
        for f in frags:
            learner.add(f)
        metrics = learner.update()
        assert np.isfinite(metrics["policy_loss"])
        learners[device] = learner
    cpu, gpu = learners["cpu"].weights(), learners["cuda"].weights()
    for k in cpu:
        np.testing.assert_allclose(gpu[k], cpu[k], rtol=1e-3, atol=1e-4, err_msg=k)
    # a GPU learner's checkpoint loads on a CPU learner
    other = Learner(env=env, policy=policy, ppo=PPOConfig(epochs=2, minibatch_size=64),
                    learner=LearnerConfig(train_batch_size=256, max_policy_lag=10),
                    reward_learner=_gail_factory(expert))
    other.load_state(learners["cuda"].state())
    for k, v in other.weights().items():
        np.testing.assert_array_equal(v, gpu[k], err_msg=k)


@needs_cuda
def test_a_gpu_sac_learner_takes_the_cpu_learners_steps():
    env, policy = EnvConfig(id="Pendulum-v1", num_envs=1), PolicyConfig(hidden=(32, 32), activation="relu")
    frags = _fragments(env, policy, 2, kind="squashed")
    sac = SACConfig(batch_size=32, learning_starts=0, buffer_size=1000)
    weights = {}
    for device in ("cpu", "cuda"):
        learner = OffPolicyLearner(env=env, policy=policy, sac=sac, learner=dataclasses.replace(
            LearnerConfig(algorithm="sac", train_batch_size=64), device=device))
        for f in frags:
            learner.add(f)
        learner.update()
        weights[device] = learner.weights()
    for k in weights["cpu"]:
        np.testing.assert_allclose(weights["cuda"][k], weights["cpu"][k], rtol=1e-3, atol=1e-4, err_msg=k)
