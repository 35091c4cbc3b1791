"""The policies' greedy actions (what evaluation plays) against their ``act(..., deterministic=True)``, and the
device lookup every ``act`` makes."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from distirl.nets.device import module_device
from distirl.nets.policy import PolicyConfig
from distirl.nets.squashed import make_policy

BOX_OBS = gym.spaces.Box(-np.inf, np.inf, (5,), np.float32)
SPACES = {"discrete": (BOX_OBS, gym.spaces.Discrete(4), "gaussian"),
          "gaussian": (BOX_OBS, gym.spaces.Box(-1.0, 1.0, (3,), np.float32), "gaussian"),
          "squashed": (BOX_OBS, gym.spaces.Box(-2.0, 0.5, (3,), np.float32), "squashed"),
          "deterministic": (BOX_OBS, gym.spaces.Box(-2.0, 0.5, (3,), np.float32), "deterministic")}


@pytest.mark.parametrize("name", sorted(SPACES))
def test_greedy_actions_are_the_deterministic_actions_of_act(name):
    obs_space, act_space, kind = SPACES[name]
    torch.manual_seed(0)
    policy = make_policy(obs_space, act_space, PolicyConfig(hidden=(16, 16)), kind)
    if hasattr(policy, "obs_rms"):                      # a normaliser that is not the identity
        policy.obs_rms.update(np.random.default_rng(1).normal(3.0, 2.0, (50, 5)))
    obs = np.random.default_rng(2).normal(size=(200, 5)).astype(np.float32)
    want, _, _ = policy.act(obs, deterministic=True)
    got = policy.greedy(obs)
    assert got.dtype == want.dtype and got.shape == want.shape
    np.testing.assert_array_equal(got, want)
    if name == "discrete":
        assert len(np.unique(got)) > 1                 # the comparison is not between constants


def test_module_device_is_the_first_parameter_then_buffer_then_the_cpu():
    class BuffersOnly(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.register_buffer("b", torch.zeros(2, device="meta"))

    assert module_device(torch.nn.Linear(2, 2, device="meta")) == torch.device("meta")
    assert module_device(BuffersOnly()) == torch.device("meta")
    assert module_device(torch.nn.Module()) == torch.device("cpu")
