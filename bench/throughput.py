"""Sampling and training throughput on Hopper-v5: ``python -m bench.throughput``.

Figures, each the median of ``--repeats`` runs, measured in one process so ratios are fair:
(a) single-process loops with the PPO policy's inference (a plain one-env gymnasium loop, and our
sampler stepping M copies with batched inference: the per-core limit);
(b) sampling-only runs of the system with 1 and 2 Ray rollout workers pushing to a learner that
only receives;
(c) encode + send + receive + decode seconds per step, as a fraction of sampling time per step;
(d) PPO end to end (sampling and updates) at the peers' settings.
(c), the 2-worker sampling run and (d) are measured with the queue's trust checks as shipped (CurveZMQ, the
admission gate) and, in the same repeat, with Curve off (``*_plain``), for the cost of encryption.
The last line printed is one JSON object with every figure.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace
from typing import Any

import numpy as np

from distirl.actors.sampling_probe import system_sampling
from distirl.envs.make import EnvConfig, make_env
from distirl.jobs.training import resolve_config
from distirl.nets.policy import ActorCritic, PolicyConfig
from distirl.rl.rollout import RolloutConfig, Sampler
from distirl.transport.channel import TrajectoryReceiver, TrajectorySender, TransportConfig

CONFIG = "configs/bench_hopper_ppo.yaml"


def plain_loop(env_id: str, seconds: float) -> float:
    """Steps/s of one env stepped with per-step policy inference, as a plain gymnasium loop."""
    env = make_env(EnvConfig(id=env_id, num_envs=1))
    policy = ActorCritic(env.observation_space, env.action_space, PolicyConfig())
    obs, _ = env.reset(seed=0)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        a, _, _ = policy.act(np.asarray(obs, np.float32)[None])
        obs, _, term, trunc, _ = env.step(np.clip(a[0], -1, 1))
        n += 1
        if term or trunc:
            obs, _ = env.reset()
    env.close()
    return n / (time.perf_counter() - t0)


def sampler_loop(env: EnvConfig, rollout: RolloutConfig, seconds: float) -> float:
    """Steps/s of our sampler (M copies, batched inference) in this process, no transport."""
    s = Sampler(env=env, policy=PolicyConfig(), rollout=rollout, actor_id=0, seed=0)
    s.sample()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        n += s.sample().num_steps
    s.close()
    return n / (time.perf_counter() - t0)


def transport_cost(env: EnvConfig, rollout: RolloutConfig, transport: TransportConfig, repeats: int = 200) -> float:
    """Seconds per env step to encode, send, receive and decode one fragment over loopback TCP."""
    s = Sampler(env=env, policy=PolicyConfig(), rollout=rollout, actor_id=0, seed=0)
    fragment = s.sample()
    s.close()
    rx = TrajectoryReceiver(config=transport)
    tx = TrajectorySender(rx.endpoint, transport)
    try:
        t0 = time.perf_counter()
        for _ in range(repeats):
            tx.send(fragment)
            got = rx.recv(5000)
            assert got is not None
        return (time.perf_counter() - t0) / (repeats * fragment.num_steps)
    finally:
        tx.close()
        rx.close()


def ppo_end_to_end(cfg: Any, workers: int, steps: int) -> float:
    """Env steps/s of PPO training (sampling + updates) through the Ray backend, startup excluded."""
    from distirl.actors.runner import make_backend

    backend = make_backend(cfg, num_workers=workers, serial=False, address=None)
    try:
        backend.train_step()  # warm-up update, excluded
        backend.broadcast()
        first = last = None
        t0 = time.perf_counter()
        while True:
            m = backend.train_step()
            backend.broadcast()
            first = first if first is not None else m["env_steps"] - m["batch_steps"]
            last = m["env_steps"]
            if last - first >= steps:
                break
        return (last - first) / (time.perf_counter() - t0)
    finally:
        backend.close()


def median(xs: list[float]) -> float:
    return float(statistics.median(xs))


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run every figure ``--repeats`` times and print them as JSON on the last line."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seconds", type=float, default=8.0, help="window of each sampling measurement")
    p.add_argument("--ppo-steps", type=int, default=40960, help="steps timed per PPO end-to-end run")
    p.add_argument("--skip-ppo", action="store_true")
    args = p.parse_args(argv)
    _, cfg = resolve_config(CONFIG)
    plain = replace(cfg, transport=replace(cfg.transport, curve=False))
    runs: dict[str, list[float]] = {k: [] for k in (
        "plain_loop", "sampler_1proc", "workers_1", "workers_2", "transport_fraction",
        "wire_s_per_step", "send_fraction_w2", "learner_busy_w2", "ppo_workers_2",
        "wire_s_per_step_plain", "workers_2_plain", "transport_fraction_plain", "ppo_workers_2_plain")}
    for _ in range(args.repeats):
        runs["plain_loop"].append(plain_loop(cfg.env.id, args.seconds))
        runs["sampler_1proc"].append(sampler_loop(cfg.env, cfg.rollout, args.seconds))
        for c, tag in ((cfg, ""), (plain, "_plain")):
            wire = transport_cost(c.env, c.rollout, c.transport)
            runs[f"wire_s_per_step{tag}"].append(wire)
            for w in (1, 2) if not tag else (2,):
                r = system_sampling(c, w, args.seconds)
                runs[f"workers_{w}{tag}"].append(r["steps_per_s"])
                if w == 2:
                    runs[f"transport_fraction{tag}"].append(wire / r["sample_s_per_step"])
                    if not tag:
                        runs["send_fraction_w2"].append(r["send_fraction"])
                        runs["learner_busy_w2"].append(r["learner_busy_fraction"])
            if not args.skip_ppo:
                runs[f"ppo_workers_2{tag}"].append(ppo_end_to_end(c, 2, args.ppo_steps))
    out: dict[str, Any] = {k: median(v) for k, v in runs.items() if v}
    out["ratio_workers2_curve_vs_plain"] = median([a / b for a, b in zip(runs["workers_2"], runs["workers_2_plain"])])
    if not args.skip_ppo:
        out["ratio_ppo_curve_vs_plain"] = median([a / b for a, b in zip(runs["ppo_workers_2"],
                                                                        runs["ppo_workers_2_plain"])])
    out["ratio_workers2_vs_sampler_1proc"] = median(
        [b / a for a, b in zip(runs["sampler_1proc"], runs["workers_2"])])
    out["ratio_workers2_vs_plain_loop"] = median([b / a for a, b in zip(runs["plain_loop"], runs["workers_2"])])
    out["ratio_workers2_vs_workers1"] = median([b / a for a, b in zip(runs["workers_1"], runs["workers_2"])])
    out.update(env_id=cfg.env.id, num_envs=cfg.env.num_envs, fragment_length=cfg.rollout.fragment_length,
               repeats=args.repeats, runs=runs)
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
