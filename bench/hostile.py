"""The queue under attack: ``python -m bench.hostile [--messages 10000] [--poisoned 600]``.

A CartPole PPO run (2 Ray rollout workers) trains while, from this process, (a) a peer without the run's keys
pushes real fragments and thousands more open connections that offer no keys (a handshake flood), (b) a peer
holding the keys (a compromised worker) pushes malformed messages (random bytes, truncated and cut frames, extra
frames, 200 empty frames more, bit-flipped headers of real fragments, a 2^39-element shape, an empty array of
dims 2^39 x 2^39 x 0, dtype ``object``, deeply nested headers) and (c) well-formed poisoned fragments (NaN / inf
rewards, rewards of 3e38, NaN observations, observation width 7, policy version 2^40, actor id 999, and
log-probabilities of -1e3 at the learner's current version, which would overflow PPO's ratio). Reports what
was refused, rejected by reason and admitted, whether training went on, and the evaluation at the end beside an
undisturbed run of the same config, seed and number of updates, measured in the same process. The last line is
one JSON object.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import socket
import threading
import time
from typing import Any

import msgpack
import numpy as np

from distirl.actors.runner import backend_kwargs, make_backend
from distirl.jobs.training import resolve_config
from distirl.rl.rollout import Sampler
from distirl.transport.channel import TrajectorySender, fragment_message
from distirl.transport.wire import encode

CONFIG = "configs/cartpole_ppo.yaml"
SETTINGS = ["learner.train_batch_size=1024", "workers.step_timeout_s=2"]


def malformed(frames: list[bytes], rng: np.random.Generator, i: int) -> list[bytes]:
    """The i-th malformed variant of a real fragment's frames."""
    kind = i % 10
    header = bytearray(frames[0])
    if kind == 0:
        return [rng.bytes(int(rng.integers(1, 200)))]
    if kind == 1:
        return [bytes(header[: len(header) // 2])] + frames[1:]
    if kind == 2:
        return [bytes(header)] + [f[: len(f) // 2] for f in frames[1:]]
    if kind == 3:
        return frames + [b"extra"]
    if kind == 4:
        j = int(rng.integers(0, len(header)))
        header[j] ^= 1 << int(rng.integers(0, 8))
        return [bytes(header)] + frames[1:]
    if kind == 5:
        h = msgpack.unpackb(bytes(header))
        h["arrays"][0][2] = [2 ** 39]
        return [msgpack.packb(h)] + frames[1:]
    if kind == 6:
        h = msgpack.unpackb(bytes(header))
        h["arrays"][0][1] = "object"
        return [msgpack.packb(h)] + frames[1:]
    if kind == 7:
        return [b"\x91" * 5000 + b"\x00"]               # a header of 5,000 nested one-element arrays
    if kind == 8:
        h = msgpack.unpackb(bytes(header))
        h["arrays"][0][2] = [2 ** 39, 2 ** 39, 0]         # an empty array of absurd dims
        return [msgpack.packb(h), b""] + frames[2:]
    return frames + [b""] * 200                          # far more frames than any message may have


def poisoned(f, i: int, version: int):
    """The i-th well-formed poisoned fragment; ``version``: the learner's policy version as last seen."""
    kind, seq = i % 8, 10 ** 7 + i
    if kind == 0:
        return dataclasses.replace(f, rewards=np.full_like(f.rewards, np.nan), seq=seq)
    if kind == 1:
        return dataclasses.replace(f, rewards=np.full_like(f.rewards, np.inf), seq=seq)
    if kind == 2:
        return dataclasses.replace(f, obs=np.full_like(f.obs, np.nan), seq=seq)
    if kind == 3:
        wide = np.zeros(f.obs.shape[:2] + (7,), np.float32)
        return dataclasses.replace(f, obs=wide, next_obs=wide, seq=seq)
    if kind == 4:
        return dataclasses.replace(f, policy_version=2 ** 40, seq=seq)
    if kind == 5:
        return dataclasses.replace(f, rewards=np.full_like(f.rewards, 3e38), seq=seq)    # finite, yet overflows
    if kind == 6:                   # a version the learner holds, so the fragment reaches the log-prob audit
        return dataclasses.replace(f, log_probs=np.full_like(f.log_probs, -1e3), policy_version=version, seq=seq)
    return dataclasses.replace(f, actor_id=999, seq=seq)


GREETING = b"\xff" + b"\0" * 8 + b"\x7f\x03\x00" + b"NULL".ljust(20, b"\0") + b"\0" * 32
"""A ZMTP 3.0 greeting offering the NULL mechanism: a peer with no keys at all."""


def handshake_flood(address: str, count: int) -> None:
    """Open ``count`` TCP connections to ``address`` (100 at a time), each offering no keys."""
    host, port = address[len("tcp://"):].rsplit(":", 1)
    for start in range(0, count, 100):
        peers = []
        for _ in range(min(100, count - start)):
            try:
                peers.append(socket.create_connection((host, int(port)), timeout=2))
                peers[-1].sendall(GREETING)
            except OSError:
                break
        time.sleep(0.1)
        for peer in peers:
            peer.close()


def run(updates: int, attack: dict[str, int] | None, seed: int) -> dict[str, Any]:
    """``updates`` learner updates, under ``attack`` (message counts) or undisturbed."""
    _, cfg = resolve_config(CONFIG, SETTINGS + [f"run.seed={seed}"])
    backend = make_backend(cfg, num_workers=2, serial=False, address=None)
    sampler = Sampler(**backend_kwargs(cfg, 2)[1][0])
    template = sampler.sample()
    sampler.close()
    rng = np.random.default_rng(seed)
    senders: list[TrajectorySender] = []
    version = 0                 # the learner's, as the driver last saw it (read by the insider's thread)
    threads: list[threading.Thread] = []
    if attack:
        insider, stranger = TrajectorySender(backend.endpoint), TrajectorySender(backend.endpoint.address)
        senders += [insider, stranger]
        frames = [bytes(memoryview(x)) for x in encode(fragment_message(template))]
        garbage = [malformed(frames, rng, i) for i in range(attack["messages"])]

        def push() -> None:
            for m in garbage:
                insider.send_frames(m)
            for i in range(attack["poisoned"]):
                insider.send(poisoned(template, i, version))
        threads.append(threading.Thread(target=push, daemon=True))
        for _ in range(3):                                  # a stranger's messages wait on its side forever
            stranger.send_frames(frames)
        threads.append(threading.Thread(target=handshake_flood, args=(backend.endpoint.address, attack["handshakes"]),
                                        daemon=True))
    t0 = time.perf_counter()
    try:
        for t in threads:
            t.start()
        metrics = {}
        for _ in range(updates):
            metrics = backend.train_step()
            version = int(metrics["policy_version"])
            backend.broadcast()
        deadline = time.monotonic() + 120
        sent = attack["messages"] + attack["poisoned"] if attack else 0
        while attack and (any(t.is_alive() for t in threads) or metrics["dropped_messages"] < sent) \
                and time.monotonic() < deadline:
            metrics = backend.train_step()
            version = int(metrics["policy_version"])
            backend.broadcast()
        wall = time.perf_counter() - t0
        final = backend.evaluate(5)
    finally:
        for s in senders:
            s._sock.close(linger=0)
        backend.close()
    kept_out = {k: int(v) for k, v in metrics.items() if k.startswith(("rejected_", "refused_"))}
    return {"policy_version": int(metrics["policy_version"]), "eval_return": float(final), "wall_s": wall,
            "dropped_messages": int(metrics["dropped_messages"]), "mean_policy_lag": float(metrics["mean_policy_lag"]),
            **kept_out}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """An attacked run and an undisturbed one, same config and seed; prints both as JSON."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--messages", type=int, default=10_000, help="malformed messages from the insider")
    p.add_argument("--poisoned", type=int, default=600, help="well-formed poisoned fragments from the insider")
    p.add_argument("--handshakes", type=int, default=3_000, help="connections offering no keys (a handshake flood)")
    p.add_argument("--updates", type=int, default=40)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    attacked = run(args.updates, {"messages": args.messages, "poisoned": args.poisoned,
                                  "handshakes": args.handshakes}, args.seed)
    clean = run(attacked["policy_version"], None, args.seed)      # as many updates as the attacked run made
    out = {"attacked": attacked, "undisturbed": clean, "sent": args.messages + args.poisoned}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
