"""Algorithm 1's episodes on rollout workers: the episode message and its checks, the Ray collector against the
in-process one, garbage on its queue, and the mpc job with ``actors.rollout_workers``."""
from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import zmq
from test_mpc import TINY

from distirl.actors.mbrl_collector import RayCollector, episode_message, message_episode
from distirl.cli import main as cli_main
from distirl.planning.dynamics import DynamicsConfig, DynamicsModel
from distirl.planning.loop import Episode, LocalCollector
from distirl.planning.mpc import LocalPlanner, MPCController, PlannerConfig
from distirl.planning.tasks import make_task
from distirl.transport.channel import TrajectorySender
from distirl.transport.wire import WireError, decode, encode

MODEL = DynamicsConfig(hidden=16, layers=2, epochs=3)
PLANNER = PlannerConfig(optimizer="cem", horizon=4, budget=40, population=20)
LO, HI = np.array([-2.0]), np.array([2.0])


def _episode(t: int = 5, **kw) -> Episode:
    rng = np.random.default_rng(t)
    fields = dict(obs=rng.normal(size=(t + 1, 3)).astype(np.float32),
                  actions=rng.normal(size=(t, 1)).astype(np.float32),
                  ret=-12.5, env_steps=2 * t, terminated=False, seed=77, plan_ms=3.5, plans=t, evaluations=40 * t)
    fields.update(kw)
    return Episode(**fields)


def _roundtrip(message):
    return message_episode(decode(encode(message)))


def test_episode_message_round_trip_is_exact():
    ep = _episode()
    back = _roundtrip(episode_message(ep, worker_id=1, seq=4, version=3))
    for name in ("ret", "env_steps", "terminated", "seed", "plan_ms", "plans", "evaluations"):
        assert getattr(back, name) == getattr(ep, name)
    assert np.array_equal(back.obs, ep.obs) and np.array_equal(back.actions, ep.actions)
    assert back.obs.flags.writeable                      # a copy, not a view of the received frame


@pytest.mark.parametrize("mutate,match", [
    (lambda m: m.meta.pop("ret"), "meta field 'ret' must be float"),
    (lambda m: m.meta.update(plans="3"), "meta field 'plans' must be int"),
    (lambda m: m.meta.update(terminated=1), "meta field 'terminated' must be bool"),
    (lambda m: m.arrays.update(obs=m.arrays["obs"].astype(np.float64)), "array 'obs' missing or not float32"),
    (lambda m: m.arrays.pop("actions"), "array 'actions' missing"),
    (lambda m: m.arrays.update(obs=m.arrays["obs"][:3]), "must have one row more than actions"),
    (lambda m: m.meta.update(env_steps=1), "env_steps 1 < decisions 5"),
    (lambda m: m.meta.update(plans=-1), "negative counters"),
    (lambda m: m.meta.update(evaluations=-40), "negative counters"),
])
def test_malformed_episode_messages_name_the_field(mutate, match):
    msg = episode_message(_episode(), worker_id=0, seq=0, version=1)
    mutate(msg)
    with pytest.raises(WireError, match=match) as info:
        _roundtrip(msg)
    assert info.value.reason == "bad_episode"


def _local(env, model):
    planner = LocalPlanner(model=model, task=make_task(env), config=PLANNER, lower=LO, upper=HI)
    return LocalCollector(env=env, controller=MPCController(planner=planner, config=PLANNER), action_repeat=2,
                          lower=LO, upper=HI)


def _same(a: list[Episode], b: list[Episode]) -> None:
    assert [e.seed for e in a] == [e.seed for e in b]
    for x, y in zip(a, b):
        assert np.array_equal(x.obs, y.obs) and np.array_equal(x.actions, y.actions)
        assert (x.ret, x.env_steps, x.plans, x.evaluations) == (y.ret, y.env_steps, y.plans, y.evaluations)


def test_ray_collector_equals_local_collector_and_survives_garbage(ray_session):
    env = gym.make("Pendulum-v1", max_episode_steps=16)
    model = DynamicsModel(state_dim=3, action_dim=1, config=MODEL, seed=0)
    local = _local(env, model)
    ray_c = RayCollector(num_workers=2, env_id="Pendulum-v1", env_kwargs={"max_episode_steps": 16}, action_repeat=2,
                         model_config=MODEL, planner=PLANNER, lower=LO, upper=HI, cpus=0.5)
    try:
        seeds = [11, 12, 13]
        rand_local, rand_ray = local.collect("random", seeds), ray_c.collect("random", seeds)
        _same(rand_local, rand_ray)
        s = np.concatenate([e.obs[:-1] for e in rand_local])
        a = np.concatenate([e.actions for e in rand_local])
        s2 = np.concatenate([e.obs[1:] for e in rand_local])
        model.train(s, a, s2)
        ray_c.set_model(model)
        # garbage and forgeries on the queue from a peer with worker 0's keys: counted by reason, and no episode is
        # lost (seed 22 is worker 1's: a forged claim on it is rejected and the real one still arrives); a peer
        # without the keys is refused at the handshake
        insider = TrajectorySender(ray_c.receiver.endpoint)
        stranger = zmq.Context.instance().socket(zmq.PUSH)
        stranger.connect(ray_c.receiver.endpoint.address)
        stranger.send_multipart([b"\x00garbage"])
        insider.send_frames([b"\x00garbage"])
        insider.send_frames(encode(episode_message(_episode(), worker_id=9, seq=0, version=1))[:1])
        insider.send_frames(encode(episode_message(_episode(), worker_id=9, seq=1, version=1)))   # no worker 9
        forged = _episode(seed=22, actions=np.zeros((5, 1), np.float32))
        insider.send_message(episode_message(forged, worker_id=1, seq=10 ** 6, version=1))        # as worker 1
        insider.send_message(episode_message(forged, worker_id=0, seq=10 ** 6, version=1))        # not its seed
        insider.send_message(episode_message(_episode(obs=np.full((6, 3), np.nan, np.float32)), worker_id=0,
                                             seq=10 ** 6, version=1))
        mpc_local, mpc_ray = local.collect("mpc", [21, 22, 23]), ray_c.collect("mpc", [21, 22, 23])
        insider.close()
        stranger.close(linger=0)
        _same(mpc_local, mpc_ray)
        assert all(e.plans == 8 and e.evaluations == 8 * 40 for e in mpc_ray)      # 16 steps / repeat 2 decisions
        assert ray_c.rejected == {"bad_header": 1, "frame_count": 1, "unknown_actor": 1, "impersonation": 1,
                                  "unassigned_seed": 1, "not_finite": 1} and ray_c.unexpected == 0
        counters = ray_c.counters()
        assert counters["dropped_messages"] == 6 and counters["rejected_impersonation"] == 1
        assert counters["admitted_episodes"] == 6 and counters["refused_handshakes"] >= 1
    finally:
        ray_c.close()


def test_ray_collector_reports_a_worker_error(ray_session):
    ray_c = RayCollector(num_workers=1, env_id="Pendulum-v1", env_kwargs={"max_episode_steps": 8}, action_repeat=1,
                         model_config=MODEL, planner=PLANNER, lower=LO, upper=HI, cpus=0.5)
    try:
        with pytest.raises(Exception, match="holds model version -1, asked for 5"):
            ray_c.version = 5                                # weights never published
            ray_c.collect("mpc", [1])
    finally:
        ray_c.close()


def test_mpc_job_with_rollout_workers_matches_in_process(tmp_path, ray_session):
    def run(name: str, extra: list[str]) -> dict:
        args = ["--config", "configs/mpc_pendulum.yaml", "--out", str(tmp_path), "--no-progress",
                "--set", f"run.name={name}"] + sum((["--set", o] for o in TINY + extra), [])
        assert cli_main(args) == 0
        return json.loads((tmp_path / name / "summary.json").read_text())

    # with a history model: the workers' controllers build the model state as the in-process one does
    local = run("local", ["model.history=1"])
    remote = run("workers", ["model.history=1", "actors.rollout_workers=2", "actors.collector_cpus=0.5"])
    assert remote["rollout_workers"] == 2 and local["rollout_workers"] == 0 and remote["dropped_messages"] == 0
    assert remote["unexpected_episodes"] == 0 and remote["admitted_episodes"] == remote["received_messages"] > 0
    assert remote["env_steps"] == local["env_steps"] and remote["eval_returns"] == local["eval_returns"]
    assert remote["evaluations_per_plan"] == local["evaluations_per_plan"] > 0


def test_rollout_workers_and_planner_actors_together_are_rejected():
    from distirl.config import ConfigError
    from distirl.jobs.training import resolve_config

    with pytest.raises(ConfigError, match="rollout_workers and actors.num_planners cannot both be > 0"):
        resolve_config("configs/mpc_pendulum.yaml", ["actors.rollout_workers=2", "actors.num_planners=2"])
