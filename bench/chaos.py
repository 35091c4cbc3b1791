"""Chaos soak: ``python -m bench.chaos [--minutes 30] [--kill-every 60] [--garbage-per-s 10]``.

A PPO Hopper run (``configs/bench_hopper_ppo.yaml``, 2 Ray rollout workers, unlimited worker restarts) trains for
``--minutes`` while, from this process, one rollout worker's process is killed (SIGKILL) every ``--kill-every``
seconds, in turn, and malformed messages go out at ``--garbage-per-s``: half from a peer holding worker 0's keys
(each one that left must be rejected and counted: ``malformed_sent.insider`` against ``dropped_messages``), half
from a stranger without keys (refused at the handshake; its messages never leave its side).
Every 30 s it records the resident memory and open file descriptors of the driver, the learner and each worker.
Then an undisturbed run of the same config and seed makes as many updates. Reports the faults counted, memory and
descriptors at the start and the end, and both final evaluations (10 episodes). The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import ray
import zmq

from bench.hostile import malformed
from distirl.actors.runner import backend_kwargs, make_backend
from distirl.jobs.training import resolve_config
from distirl.rl.rollout import Sampler
from distirl.transport.channel import TrajectorySender, TransportConfig, fragment_message
from distirl.transport.wire import encode

CONFIG = "configs/bench_hopper_ppo.yaml"
SETTINGS = ["workers.max_restarts=-1"]


def usage(pids: dict[str, int]) -> dict[str, dict[str, float]]:
    """RSS (MiB) and open descriptors of each named process still alive (from ``/proc``: Linux)."""
    out = {}
    for name, pid in pids.items():
        try:
            status = Path(f"/proc/{pid}/status").read_text()
            rss_kib = next(int(line.split()[1]) for line in status.splitlines() if line.startswith("VmRSS:"))
            out[name] = {"rss_mib": round(rss_kib / 1024, 1), "fds": len(os.listdir(f"/proc/{pid}/fd"))}
        except (OSError, StopIteration):
            pass
    return out


def _pids(backend: Any) -> dict[str, int]:
    pids = {"driver": os.getpid(), "learner": ray.get(backend.learner.ping.remote(), timeout=30)}
    for i, w in enumerate(backend.workers):
        try:
            pids[f"worker{i}"] = ray.get(w.ping.remote(), timeout=10)
        except Exception:  # restarting just now: sampled at the next round
            pass
    return pids


def run(seconds: float, updates: int | None, chaos: dict[str, float] | None, seed: int) -> dict[str, Any]:
    """Train for ``seconds`` (or ``updates`` updates), under ``chaos`` or undisturbed."""
    _, cfg = resolve_config(CONFIG, SETTINGS + [f"run.seed={seed}"])
    backend = make_backend(cfg, num_workers=2, serial=False, address=None)
    stop = threading.Event()
    kills, sent, samples = [0], {"insider": 0, "stranger": 0}, []
    threads: list[threading.Thread] = []
    senders: list[TrajectorySender] = []
    if chaos:
        sampler = Sampler(**backend_kwargs(cfg, 2)[1][0])
        frames = [bytes(memoryview(x)) for x in encode(fragment_message(sampler.sample()))]
        sampler.close()
        quick = TransportConfig(send_timeout_ms=100)
        insider = TrajectorySender(backend.endpoint, quick)
        stranger = TrajectorySender(backend.endpoint.address, quick)
        senders += [insider, stranger]

        def kill_loop() -> None:
            i = 0
            while not stop.wait(chaos["kill_every"]):
                try:
                    os.kill(ray.get(backend.workers[i % 2].ping.remote(), timeout=10), signal.SIGKILL)
                    kills[0] += 1
                except Exception:  # the worker is restarting: try the other one next time
                    pass
                i += 1

        def garbage_loop(sender: TrajectorySender, key: str, offset: int) -> None:
            i, rng = offset, np.random.default_rng(seed + offset)
            while not stop.wait(2.0 / chaos["garbage_per_s"]):
                try:
                    sender.send_frames(malformed(frames, rng, i))
                    sent[key] += 1
                except zmq.Again:              # the stranger has no pipe between refused handshakes
                    pass
                i += 2

        threads = [threading.Thread(target=kill_loop, daemon=True),
                   threading.Thread(target=garbage_loop, args=(insider, "insider", 0), daemon=True),
                   threading.Thread(target=garbage_loop, args=(stranger, "stranger", 1), daemon=True)]
    t0 = time.monotonic()
    metrics: dict[str, Any] = {}
    n = 0
    try:
        for t in threads:
            t.start()
        samples.append(usage(_pids(backend)))
        last_sample = t0
        while (time.monotonic() - t0 < seconds) if updates is None else (n < updates):
            metrics = backend.train_step()
            backend.broadcast()
            n += 1
            if time.monotonic() - last_sample > 30:
                samples.append(usage(_pids(backend)))
                last_sample = time.monotonic()
        stop.set()
        for t in threads:
            t.join(timeout=30)
        samples.append(usage(_pids(backend)))
        final = backend.evaluate(10)
    finally:
        stop.set()
        for s in senders:
            s._sock.close(linger=0)
        backend.close()
    kept_out = {k: int(v) for k, v in metrics.items() if k.startswith(("rejected_", "refused_")) and v}
    return {"updates": n, "wall_s": round(time.monotonic() - t0, 1), "env_steps": int(metrics["env_steps"]),
            "eval_return": round(float(final), 1), "worker_kills": kills[0], "worker_restarts": backend.restarts,
            "malformed_sent": sent, "dropped_messages": int(metrics.get("dropped_messages", 0)),
            "kept_out": kept_out, "usage_first": samples[0], "usage_last": samples[-1],
            "rss_max_mib": {k: max(s[k]["rss_mib"] for s in samples if k in s) for k in samples[0]}}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """A soaked run and an undisturbed one of as many updates; prints both as JSON."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--kill-every", type=float, default=60.0, help="seconds between worker kills")
    p.add_argument("--garbage-per-s", type=float, default=10.0, help="malformed messages per second")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        soaked = run(60 * args.minutes, None, {"kill_every": args.kill_every, "garbage_per_s": args.garbage_per_s},
                     args.seed)
        clean = run(0, soaked["updates"], None, args.seed)
    finally:
        ray.shutdown()
    out = {"soaked": soaked, "undisturbed": clean, "minutes": args.minutes}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
