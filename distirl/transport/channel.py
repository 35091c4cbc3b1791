"""ZeroMQ trajectory stream: rollout workers PUSH fragments (or, for model-based RL, whole episodes), the learner
PULLs them.

High-water marks bound the queue on both ends, so a slow learner makes senders block instead of
growing memory. With ``transport.curve`` (the default) the stream is CurveZMQ-encrypted and only senders holding
the receiver's per-run keys get through (:mod:`distirl.transport.auth`); refused handshakes are counted.
ZeroMQ disconnects a peer whose frame exceeds the message limit (plus :data:`FRAME_HEADROOM`) before buffering
it; the receiver reads a message frame by frame and lets go of one with too many frames or bytes in all; malformed
messages are rejected, counted by reason, and logged once per reason. ZeroMQ delivers a message only once all its
frames have arrived, so a sender that never finishes one costs libzmq's buffer what it has sent of it: with Curve
only a holder of the run's keys can do that.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import zmq

from distirl.transport.auth import CurveServer, Endpoint, curve_client, sender_of
from distirl.transport.wire import (
    DEFAULT_MAX_BYTES,
    MAX_ARRAYS,
    MAX_HEADER_BYTES,
    Message,
    WireError,
    decode,
    encode,
    pack,
    unpack,
)
from distirl.types import Fragment, RejectionCounter

log = logging.getLogger(__name__)

FRAME_HEADROOM = 4096
"""Bytes by which ZeroMQ's per-frame limit exceeds the message limit: Curve's framing adds a few dozen bytes to
each frame, so a frame near the limit still arrives and is rejected (counted) by :func:`decode` instead of
dropping its peer."""


@dataclass(frozen=True)
class TransportConfig:
    """Queue bounds and limits of the trajectory stream."""

    sndhwm: int = 4
    """Messages a sender may queue before ``send`` blocks."""
    rcvhwm: int = 8
    """Messages the learner's socket buffers before senders are pushed back (>= 2: with Curve, libzmq 4.3's
    receiver stalls mid-message at 1)."""
    max_message_bytes: int = 0
    """Largest accepted message; 0: derived by the receiver's owner from what it expects (a small multiple of one
    fragment's bytes, :func:`message_limit`). Larger ones are refused (the peer is disconnected) or rejected."""
    send_timeout_ms: int = 60_000
    """A send blocked longer than this raises (the learner is gone)."""
    curve: bool = True
    """CurveZMQ encryption and authentication with per-run keys; off only for plain-TCP experiments."""

    def __post_init__(self) -> None:
        for name in ("sndhwm", "rcvhwm", "send_timeout_ms"):
            if getattr(self, name) < 1:
                raise ValueError(f"transport.{name} must be >= 1, got {getattr(self, name)}")
        if self.rcvhwm < 2:
            raise ValueError(f"transport.rcvhwm must be >= 2 (libzmq's Curve receiver stalls at 1), got {self.rcvhwm}")
        if self.max_message_bytes < 0:
            raise ValueError(f"transport.max_message_bytes must be >= 0, got {self.max_message_bytes}")


def message_limit(config: TransportConfig, expected_bytes: int, factor: int = 4) -> int:
    """The message size limit: ``transport.max_message_bytes`` if set, else ``factor`` times the bytes of the
    largest message the receiver expects plus a header's worth."""
    if config.max_message_bytes:
        return config.max_message_bytes
    return factor * int(expected_bytes) + MAX_HEADER_BYTES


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


def pack_fragments(fragments: list[Fragment]) -> np.ndarray:
    """Fragments as one uint8 buffer (what a learner group's all-gather moves)."""
    return pack([fragment_message(f) for f in fragments])


def unpack_fragments(buffer: np.ndarray, max_bytes: int = DEFAULT_MAX_BYTES) -> list[Fragment]:
    """The fragments of :func:`pack_fragments`, each checked as a received message is."""
    return [message_fragment(m) for m in unpack(buffer, max_bytes=max_bytes)]


class TrajectorySender:
    """PUSH socket of one rollout worker, connected to the learner's endpoint (a plain address string connects
    without Curve: a receiver with Curve refuses it)."""

    POLL_MS = 100
    """How often a blocked send checks whether it should give up (a new learner endpoint, a stop)."""

    def __init__(self, endpoint: Endpoint | str, config: TransportConfig = TransportConfig()) -> None:
        endpoint = Endpoint(endpoint) if isinstance(endpoint, str) else endpoint
        self._ctx = zmq.Context.instance()
        self._sock = self._ctx.socket(zmq.PUSH)
        self._sock.setsockopt(zmq.SNDHWM, config.sndhwm)
        self._sock.setsockopt(zmq.SNDTIMEO, config.send_timeout_ms)
        self._sock.setsockopt(zmq.LINGER, 2000)
        curve_client(self._sock, endpoint)
        self._sock.connect(endpoint.address)
        self.endpoint = endpoint
        self._timeout_s = config.send_timeout_ms / 1000

    def send(self, fragment: Fragment, interrupted: Callable[[], bool] = lambda: False) -> int:
        """Send one fragment (blocks while the queue is full); returns the bytes sent, or 0 when ``interrupted()``
        turned true while it waited (the fragment is dropped)."""
        return self.send_message(fragment_message(fragment), interrupted)

    def send_message(self, message: Message, interrupted: Callable[[], bool] = lambda: False) -> int:
        """Send any wire message, waiting while the queue is full: zmq.Again after ``send_timeout_ms``; 0 (not
        sent) as soon as ``interrupted()`` is true, checked every ``POLL_MS`` while it waits."""
        frames = encode(message)
        deadline = time.monotonic() + self._timeout_s
        while True:
            try:
                self._sock.send_multipart(frames, flags=zmq.NOBLOCK, copy=False)
                return sum(len(memoryview(f)) for f in frames)
            except zmq.Again:
                if interrupted():
                    return 0
                if time.monotonic() >= deadline:
                    raise
                self._sock.poll(self.POLL_MS, zmq.POLLOUT)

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
        self.rejected = RejectionCounter("a malformed message", log)
        self.received = 0

    def accept(self, frames: list) -> Any | None:
        """What ``parse`` makes of ``frames``, or None after counting and logging the rejection."""
        try:
            item = self._parse(decode(frames, max_bytes=self._max_bytes))
        except WireError as exc:
            self.rejected.note(exc)
            return None
        self.received += 1
        return item


    @property
    def num_rejected(self) -> int:
        """Messages rejected so far, all reasons together."""
        return sum(self.rejected.values())


class TrajectoryReceiver:
    """PULL socket of the learner; binds a free port and decodes what arrives (fragments, or ``parse``'s type).

    ``max_bytes`` limits a message (default: ``transport.max_message_bytes``, else the wire format's ceiling);
    ZeroMQ drops a peer whose frame is larger before buffering it. With ``config.curve`` the socket has its own
    context and ZAP handler, each of ``senders`` senders its own keys (:meth:`endpoint_for`; :attr:`endpoint` is
    sender 0's), and :attr:`last_sender` says which sender the last message came from."""

    def __init__(self, host: str = "127.0.0.1", config: TransportConfig = TransportConfig(),
                 parse: Callable[[Message], Any] = message_fragment, max_bytes: int | None = None,
                 senders: int = 1) -> None:
        max_bytes = max_bytes or config.max_message_bytes or DEFAULT_MAX_BYTES
        self._ctx = zmq.Context() if config.curve else zmq.Context.instance()
        self._sock = self._ctx.socket(zmq.PULL)
        self._sock.setsockopt(zmq.RCVHWM, config.rcvhwm)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.MAXMSGSIZE, max_bytes + FRAME_HEADROOM)
        self.curve = CurveServer(self._ctx, self._sock, senders) if config.curve else None
        port = self._sock.bind_to_random_port(f"tcp://{host}")
        self.address = f"tcp://{host}:{port}"
        self.endpoint = self.endpoint_for(0)
        self.last_sender: int | None = None
        self.decoder = FrameDecoder(max_bytes, parse)
        self.max_bytes = max_bytes
        self.bytes_received = 0

    def endpoint_for(self, sender: int) -> Endpoint:
        """What sender ``sender`` (0 .. senders - 1) connects with: the address and, with Curve, its own keys."""
        return self.curve.endpoint(self.address, sender) if self.curve else Endpoint(self.address)

    def poll(self, timeout_ms: int) -> bool:
        """True when a message is waiting (within ``timeout_ms``)."""
        return bool(self._sock.poll(timeout_ms))

    def recv(self, timeout_ms: int) -> Any | None:
        """The next valid fragment (or parsed message), or None when nothing valid arrived within ``timeout_ms``
        (it never blocks longer: a message that ``poll`` saw but whose peer ZeroMQ then dropped is no message)."""
        if not self.poll(timeout_ms):
            return None
        try:
            first = self._sock.recv(zmq.NOBLOCK, copy=False)
        except zmq.Again:
            return None
        self.last_sender = sender_of(first) if self.curve else None
        frames = self._read_rest(first)
        return None if frames is None else self.decoder.accept(frames)

    def _read_rest(self, first: zmq.Frame) -> list | None:
        """The frames of the message that starts with ``first``; past ``MAX_ARRAYS + 1`` frames or ``max_bytes``
        in all, the rest is read and let go one frame at a time and the message is counted as rejected (None), so
        a message of endless small frames holds no more than the limit here."""
        frames, size, error = [first], len(first.buffer), None
        more = first.more
        while more:
            frame = self._sock.recv(copy=False)    # the rest of a message is delivered with its first frame
            more, size = frame.more, size + len(frame.buffer)
            if error is None and len(frames) > MAX_ARRAYS:
                error = WireError("frame_count", f"more than {MAX_ARRAYS + 1} frames")
            elif error is None and size > self.max_bytes:
                error = WireError("too_large", f"message exceeds the limit of {self.max_bytes} bytes")
            if error is None:
                frames.append(frame)
            else:
                frames.clear()
        self.bytes_received += size
        if error is not None:
            self.decoder.rejected.note(error)
            return None
        return frames

    @property
    def refused(self) -> int:
        """Handshakes refused (senders without this run's keys); 0 without Curve."""
        return self.curve.refused if self.curve else 0

    def close(self) -> None:
        """Close the socket (and the Curve handler and context it owns)."""
        if self.curve:
            self.curve.close()
        self._sock.close()
        if self.curve:
            self._ctx.term()
