"""ZeroMQ trajectory stream: rollout workers PUSH fragments (or, for model-based RL, whole episodes), the learner
PULLs them.

High-water marks bound the queue on both ends, so a slow learner makes senders block instead of
growing memory. Malformed messages are rejected, counted by reason, and logged once per reason.
"""
from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass
from typing import Any, Callable

import zmq

from distirl.transport.wire import DEFAULT_MAX_BYTES, Message, WireError, decode, encode
from distirl.types import Fragment

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TransportConfig:
    """Queue bounds and limits of the trajectory stream."""

    sndhwm: int = 4
    """Messages a sender may queue before ``send`` blocks."""
    rcvhwm: int = 8
    """Messages the learner's socket buffers before senders are pushed back."""
    max_message_bytes: int = DEFAULT_MAX_BYTES
    """Largest accepted message; larger ones are rejected and counted."""
    send_timeout_ms: int = 60_000
    """A send blocked longer than this raises (the learner is gone)."""

    def __post_init__(self) -> None:
        for name in ("sndhwm", "rcvhwm", "max_message_bytes", "send_timeout_ms"):
            if getattr(self, name) < 1:
                raise ValueError(f"transport.{name} must be >= 1, got {getattr(self, name)}")


def fragment_message(fragment: Fragment) -> Message:
    """The wire message that carries ``fragment``."""
    return Message(kind="fragment", actor_id=fragment.actor_id, seq=fragment.seq,
                   policy_version=fragment.policy_version, arrays=fragment.arrays())


def message_fragment(message: Message) -> Fragment:
    """The fragment inside a decoded message; ``WireError('bad_fragment')`` when it is not one."""
    if message.kind != "fragment":
        raise WireError("bad_kind", f"expected a fragment, got {message.kind!r}")
    try:
        return Fragment.from_arrays(message.arrays, policy_version=message.policy_version,
                                    actor_id=message.actor_id, seq=message.seq)
    except (TypeError, ValueError) as exc:
        raise WireError("bad_fragment", str(exc)) from None


class TrajectorySender:
    """PUSH socket of one rollout worker, connected to the learner's endpoint."""

    def __init__(self, endpoint: str, config: TransportConfig = TransportConfig()) -> None:
        self._ctx = zmq.Context.instance()
        self._sock = self._ctx.socket(zmq.PUSH)
        self._sock.setsockopt(zmq.SNDHWM, config.sndhwm)
        self._sock.setsockopt(zmq.SNDTIMEO, config.send_timeout_ms)
        self._sock.setsockopt(zmq.LINGER, 2000)
        self._sock.connect(endpoint)
        self.endpoint = endpoint

    def send(self, fragment: Fragment) -> int:
        """Send one fragment (blocks while the queue is full); returns the bytes sent."""
        return self.send_message(fragment_message(fragment))

    def send_message(self, message: Message) -> int:
        """Send any wire message (blocks while the queue is full); returns the bytes sent."""
        frames = encode(message)
        self._sock.send_multipart(frames, copy=False)
        return sum(len(memoryview(f)) for f in frames)

    def send_frames(self, frames: list) -> None:
        """Send raw frames as they are (used by fault-injection tests)."""
        self._sock.send_multipart(frames, copy=False)

    def close(self) -> None:
        """Close the socket, waiting up to LINGER for queued messages."""
        self._sock.close()


class FrameDecoder:
    """Frames -> fragments (or what ``parse`` makes of a message); malformed messages are counted by reason and
    logged once per reason. ``parse`` raises :class:`WireError` for a message that is not what it expects."""

    def __init__(self, max_message_bytes: int = DEFAULT_MAX_BYTES,
                 parse: Callable[[Message], Any] = message_fragment) -> None:
        self._max_bytes = max_message_bytes
        self._parse = parse
        self.rejected: Counter[str] = Counter()
        self.received = 0

    def accept(self, frames: list) -> Any | None:
        """What ``parse`` makes of ``frames``, or None after counting and logging the rejection."""
        try:
            item = self._parse(decode(frames, max_bytes=self._max_bytes))
        except WireError as exc:
            if self.rejected[exc.reason] == 0:
                log.warning("rejected a malformed message (%s); further ones are only counted", exc)
            self.rejected[exc.reason] += 1
            return None
        self.received += 1
        return item

    @property
    def num_rejected(self) -> int:
        """Messages rejected so far, all reasons together."""
        return sum(self.rejected.values())


class TrajectoryReceiver:
    """PULL socket of the learner; binds a free port and decodes what arrives (fragments, or ``parse``'s type)."""

    def __init__(self, host: str = "127.0.0.1", config: TransportConfig = TransportConfig(),
                 parse: Callable[[Message], Any] = message_fragment) -> None:
        self._ctx = zmq.Context.instance()
        self._sock = self._ctx.socket(zmq.PULL)
        self._sock.setsockopt(zmq.RCVHWM, config.rcvhwm)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.MAXMSGSIZE, config.max_message_bytes)
        port = self._sock.bind_to_random_port(f"tcp://{host}")
        self.endpoint = f"tcp://{host}:{port}"
        self.decoder = FrameDecoder(config.max_message_bytes, parse)
        self.bytes_received = 0

    def poll(self, timeout_ms: int) -> bool:
        """True when a message is waiting (within ``timeout_ms``)."""
        return bool(self._sock.poll(timeout_ms))

    def recv(self, timeout_ms: int) -> Any | None:
        """The next valid fragment (or parsed message), or None when nothing valid arrived within ``timeout_ms``."""
        if not self.poll(timeout_ms):
            return None
        frames = self._sock.recv_multipart(copy=False)
        self.bytes_received += sum(len(f.buffer) for f in frames)
        return self.decoder.accept(frames)

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()
