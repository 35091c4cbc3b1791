"""Rollout workers for model-based RL (Algorithm 1's data collection in parallel).

K ``EpisodeWorker`` actors each hold the environment, a copy of the dynamics model (weights by version) and an
MPC controller. The driver assigns episode seeds; each worker runs its episodes (uniform-random or MPC) and
PUSHes every one over the ZeroMQ queue as an ``episode`` message. ``RayCollector`` is the driver's side and a
:class:`~distirl.planning.loop.Collector` for :class:`~distirl.planning.loop.ModelBasedRL`.

The driver's gates are the learner's (see ``distirl.rl.admission``): the transport checks syntax (header, dtypes,
a message limit derived from the largest legitimate episode, ``EpisodeSpec.expected_bytes``), then
:func:`distirl.planning.admission.check_episode` checks meaning. A rejected episode is counted by reason and
dropped, never raised; a forged episode cannot take the place of an honest one, because it is rejected before it
consumes the seed.
"""
from __future__ import annotations

import os
import time
from collections import Counter
from typing import Any

import numpy as np
import ray

from distirl.actors.cluster import PLACE_TIMEOUT_S, ensure_ray, place
from distirl.planning.admission import EpisodeGate, EpisodeSpec, ReceivedEpisode
from distirl.planning.dynamics import DynamicsConfig, DynamicsModel
from distirl.planning.loop import Episode, LocalCollector, Policy
from distirl.planning.mpc import LocalPlanner, MPCController, PlannerConfig
from distirl.rl.admission import rejection_counters
from distirl.transport.auth import Endpoint
from distirl.transport.channel import TrajectoryReceiver, TrajectorySender, TransportConfig, message_limit
from distirl.transport.wire import Message, WireError

_META_TYPES = {"ret": float, "env_steps": int, "terminated": bool, "seed": int, "plan_ms": float, "plans": int,
               "evaluations": int}


def episode_message(episode: Episode, *, worker_id: int, seq: int, version: int) -> Message:
    """The wire message that carries ``episode`` (arrays ``obs``, ``actions``; the scalars in ``meta``)."""
    meta = {k: t(getattr(episode, k)) for k, t in _META_TYPES.items()}
    return Message(kind="episode", actor_id=worker_id, seq=seq, policy_version=version,
                   arrays={"obs": episode.obs, "actions": episode.actions}, meta=meta)


def message_episode(message: Message) -> Episode:
    """The episode inside a decoded message; ``WireError('bad_episode')`` names the field that is wrong."""
    if message.kind != "episode":
        raise WireError("bad_kind", f"expected an episode, got {message.kind!r}")
    for name in ("obs", "actions"):
        arr = message.arrays.get(name)
        if arr is None or arr.dtype != np.float32:
            raise WireError("bad_episode", f"array {name!r} missing or not float32")
    meta = {}
    for key, typ in _META_TYPES.items():
        v = message.meta.get(key)
        ok = isinstance(v, bool) if typ is bool else (isinstance(v, (int, float) if typ is float else int)
                                                      and not isinstance(v, bool))
        if not ok:
            raise WireError("bad_episode", f"meta field {key!r} must be {typ.__name__}, got {v!r:.40}")
        meta[key] = typ(v)
    try:
        return Episode(obs=np.array(message.arrays["obs"]), actions=np.array(message.arrays["actions"]), **meta)
    except (TypeError, ValueError) as exc:
        raise WireError("bad_episode", str(exc)) from None


def received_episode(message: Message) -> ReceivedEpisode:
    """The receiver's parse: :func:`message_episode` plus the header's actor id, sequence number and version."""
    return ReceivedEpisode(actor_id=message.actor_id, seq=message.seq, policy_version=message.policy_version,
                           episode=message_episode(message))


class EpisodeInbox:
    """The driver's PULL socket (Curve, one key pair per worker, a limit derived from ``spec``) and its gate."""

    def __init__(self, spec: EpisodeSpec, transport: TransportConfig = TransportConfig(),
                 host: str = "127.0.0.1") -> None:
        self.spec = spec
        self.max_bytes = message_limit(transport, spec.expected_bytes())
        self.receiver = TrajectoryReceiver(host, transport, parse=received_episode, max_bytes=self.max_bytes,
                                           senders=spec.num_workers)
        self.gate = EpisodeGate(spec)
        self._refused_at_close: int | None = None

    def take(self, timeout_ms: int, driver_version: int) -> Episode | None:
        """The next admitted episode, or None when nothing arrived within ``timeout_ms`` or what arrived was
        rejected (counted)."""
        r = self.receiver.recv(timeout_ms)
        if r is None or not self.gate.admit(r, driver_version, self.receiver.last_sender):
            return None
        return r.episode

    @property
    def rejected(self) -> dict[str, int]:
        """Messages rejected so far by reason, the transport's and admission's together."""
        return dict(Counter(self.receiver.decoder.rejected) + self.gate.rejected)

    def counters(self) -> dict[str, int]:
        """``dropped_messages``, ``rejected_<reason>``, ``refused_handshakes`` (as the learner reports them) and the
        received and admitted counts."""
        refused = self.receiver.refused if self._refused_at_close is None else self._refused_at_close
        out = rejection_counters(self.receiver.decoder.rejected, self.gate.rejected, refused)
        out.update(received_messages=self.receiver.decoder.received, admitted_episodes=self.gate.admitted)
        return out

    def close(self) -> None:
        """Close the socket (once; the counters stay readable)."""
        if self._refused_at_close is None:
            self._refused_at_close = self.receiver.refused
            self.receiver.close()


@ray.remote
class EpisodeWorker:
    """One rollout process of Algorithm 1: environment, model copy, MPC controller, PUSH socket."""

    def __init__(self, *, worker_id: int, env_id: str, env_kwargs: dict[str, Any], action_repeat: int,
                 model_config: DynamicsConfig, planner: PlannerConfig, lower: np.ndarray, upper: np.ndarray,
                 endpoint: Endpoint, transport: TransportConfig, torch_threads: int = 1) -> None:
        import gymnasium as gym
        import torch

        import distirl.envs  # noqa: F401  (registers the distirl/ ids)
        from distirl.planning.tasks import make_task

        torch.set_num_threads(torch_threads)
        env = gym.make(env_id, **env_kwargs)
        obs_dim, act_dim = int(env.observation_space.shape[0]), int(env.action_space.shape[0])
        self.model = DynamicsModel(state_dim=obs_dim, action_dim=act_dim, config=model_config)
        planner_obj = LocalPlanner(model=self.model, task=make_task(env), config=planner, lower=lower, upper=upper)
        controller = MPCController(planner=planner_obj, config=planner, history=model_config.history,
                                   action_dim=act_dim)
        self.local = LocalCollector(env=env, controller=controller, action_repeat=action_repeat, lower=lower,
                                    upper=upper)
        self.sender = TrajectorySender(endpoint, transport)
        self.worker_id, self.seq, self.version = worker_id, 0, -1

    def set_weights(self, payload: tuple[int, dict[str, np.ndarray]]) -> int:
        """Adopt ``(version, weights)``; returns the version now held."""
        version, weights = payload
        self.model.set_weights(weights, version)
        self.version = version
        return version

    def run(self, policy: Policy, seeds: list[int], version: int) -> int:
        """Run one episode per seed and send each as it ends; returns the number sent."""
        if policy == "mpc" and version != self.version:
            raise RuntimeError(f"episode worker {self.worker_id} holds model version {self.version}, "
                               f"asked for {version}")
        for seed in seeds:
            ep = self.local.collect(policy, [int(seed)])[0]
            msg = episode_message(ep, worker_id=self.worker_id, seq=self.seq, version=max(version, 0))
            self.sender.send_message(msg)
            self.seq += 1
        return len(seeds)

    def ping(self) -> int:
        """Process id (liveness)."""
        return os.getpid()


class RayCollector:
    """K episode workers; the driver PULLs their episodes from one ZeroMQ socket and returns them by seed."""

    def __init__(self, *, num_workers: int, env_id: str, env_kwargs: dict[str, Any], action_repeat: int,
                 model_config: DynamicsConfig, planner: PlannerConfig, lower: np.ndarray, upper: np.ndarray,
                 cpus: float = 1.0, address: str | None = None, transport: TransportConfig = TransportConfig(),
                 timeout_s: float = 3600.0, place_timeout_s: float = PLACE_TIMEOUT_S) -> None:

        if num_workers < 1:
            raise ValueError(f"actors.rollout_workers must be >= 1 for a Ray collector, got {num_workers}")
        import gymnasium as gym

        import distirl.envs  # noqa: F401  (registers the distirl/ ids)

        env = gym.make(env_id, **env_kwargs)
        try:
            spec = EpisodeSpec.from_env(env, action_repeat=action_repeat, num_workers=num_workers, lower=lower,
                                        upper=upper, budget=planner.budget)
        finally:
            env.close()
        ensure_ray(address)
        self.inbox = EpisodeInbox(spec, transport)
        self.receiver = self.inbox.receiver
        self.workers = [
            EpisodeWorker.options(num_cpus=cpus).remote(
                worker_id=i, env_id=env_id, env_kwargs=dict(env_kwargs), action_repeat=action_repeat,
                model_config=model_config, planner=planner, lower=lower, upper=upper,
                endpoint=self.receiver.endpoint_for(i), transport=transport)
            for i in range(num_workers)
        ]
        try:
            place(self.workers, "episode worker", cpus, place_timeout_s)
        except BaseException:
            self.inbox.close()
            raise
        self.version, self.timeout_s = -1, timeout_s
        self.unexpected = 0
        """Admitted episodes that were not asked for in the current round (left from a failed round)."""

    @property
    def rejected(self) -> dict[str, int]:
        """Messages rejected so far (malformed or not admissible), by reason."""
        return self.inbox.rejected

    def counters(self) -> dict[str, int]:
        """What was kept out (``dropped_messages``, ``rejected_<reason>``, ``refused_handshakes``), received and
        admitted episodes, and ``unexpected_episodes``: metrics and summary keys."""
        return {**self.inbox.counters(), "unexpected_episodes": self.unexpected}

    def set_model(self, model: DynamicsModel) -> None:
        """Publish the model's weights once in the object store; wait until every worker holds them."""
        ref = ray.put((model.version, model.get_weights()))
        ray.get([w.set_weights.remote(ref) for w in self.workers])
        self.version = model.version

    def collect(self, policy: Policy, seeds: list[int]) -> list[Episode]:
        """Seeds dealt round-robin to the workers; episodes returned in the order of ``seeds``."""
        if len(set(seeds)) != len(seeds):
            raise ValueError("collect: seeds must be distinct")
        k = len(self.workers)
        shares = [seeds[i::k] for i in range(k)]
        for i, share in enumerate(shares):
            self.inbox.gate.assign(i, share)               # before the worker can send: its seeds, its alone
        calls = [w.run.remote(policy, shares[i], self.version) for i, w in enumerate(self.workers) if shares[i]]
        wanted, got = set(seeds), {}
        deadline = time.monotonic() + self.timeout_s
        while len(got) < len(wanted):
            ep = self.inbox.take(200, max(self.version, 0))   # workers send random episodes as version 0
            if ep is not None:
                if ep.seed in wanted and ep.seed not in got:
                    got[ep.seed] = ep
                else:
                    self.unexpected += 1
                continue
            done, _ = ray.wait(calls, num_returns=len(calls), timeout=0)
            ray.get(done)                                  # a worker's exception surfaces here
            if len(done) == len(calls) and not self.receiver.poll(1000):
                missing = sorted(wanted - set(got))
                raise RuntimeError(f"episodes for seeds {missing[:5]} never arrived (rejected messages by "
                                   f"reason: {self.rejected})")
            if time.monotonic() > deadline:
                raise TimeoutError(f"collect: {len(wanted) - len(got)} episodes missing after {self.timeout_s} s")
        ray.get(calls)
        return [got[s] for s in seeds]

    def close(self) -> None:
        """Kill the workers and close the socket."""
        for w in self.workers:
            ray.kill(w)
        self.inbox.close()
