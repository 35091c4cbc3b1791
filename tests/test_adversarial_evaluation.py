"""A discriminator's accuracy evaluation: the expert half is reused only while D takes no step, the stop rule's
check is not repeated when D rests, and the accuracies equal a fresh evaluation's."""
from __future__ import annotations

import numpy as np
import pytest

from distirl.data.demos import Transitions
from distirl.irl.adversarial import AdversarialConfig
from distirl.irl.airl import AIRL, AIRLConfig
from distirl.irl.gail import GAIL, GAILConfig
from distirl.irl.vail import VAIL, VAILConfig


def _transitions(n: int, shift: float, seed: int) -> Transitions:
    rng = np.random.default_rng(seed)
    obs = rng.normal(shift, 1.0, (n, 3)).astype(np.float32)
    return Transitions(obs=obs, actions=rng.normal(shift, 1.0, (n, 2)).astype(np.float32),
                       next_obs=(obs + 0.1).astype(np.float32), done=np.zeros(n, bool),
                       log_probs=rng.normal(-2.0, 0.1, n).astype(np.float32))


def _learner(kind: str, stop_accuracy: float):
    schedule = AdversarialConfig(disc_updates=1, stop_accuracy=stop_accuracy, stop_permanent=False)
    expert = _transitions(300, 1.0, seed=0)
    if kind == "gail":
        return GAIL(obs_dim=3, act_dim=2, config=GAILConfig(hidden=(16,), minibatch_size=50), expert=expert,
                    schedule=schedule)
    if kind == "vail":
        return VAIL(obs_dim=3, act_dim=2, config=VAILConfig(hidden=16, minibatch_size=50), expert=expert,
                    schedule=schedule)
    return AIRL(obs_dim=3, act_dim=2, config=AIRLConfig(minibatch_size=50), expert=expert, schedule=schedule)


def _counting(learner, monkeypatch) -> list[int]:
    calls: list[int] = []
    inner = learner.over_rows
    monkeypatch.setattr(learner, "over_rows", lambda fn, t: calls.append(len(t)) or inner(fn, t))
    return calls


@pytest.mark.parametrize("kind", ["gail", "vail", "airl"])
def test_the_expert_half_is_reused_only_while_the_discriminator_rests(kind, monkeypatch):
    learner = _learner(kind, 0.0)
    policy, expert = _transitions(100, 0.0, seed=1), learner.expert
    first = learner.evaluate(policy, expert)
    calls = _counting(learner, monkeypatch)
    again = learner.evaluate(policy, expert)
    assert calls == [100] and again == first                 # only the policy rows were evaluated again
    learner.train_pass(policy, expert)
    after = learner.evaluate(policy, expert)
    assert calls[1:] == [100, 300] or calls[1:] == [300, 100]   # D moved: the expert rows again
    fresh = _learner(kind, 0.0)
    fresh.load_state(learner.state())
    assert fresh.evaluate(policy, expert) == after          # what a learner without the memo computes


def test_a_resting_discriminator_is_evaluated_once_per_update(monkeypatch):
    learner = _learner("gail", 0.01)                         # any D beats 1 %: the stop rule rests it
    policy = _transitions(100, 0.0, seed=1)
    learner.update(policy)                                   # may train D once (its first logits share a sign)
    steps, calls = learner.d_steps, _counting(learner, monkeypatch)
    out = learner.update(policy)
    assert out["disc_trained"] == 0.0 and learner.d_steps == steps
    assert calls == [100]                                    # the stop rule's check is the update's metrics
