"""CurveZMQ on the trajectory stream: keys made per receiver, a ZAP handler that admits only its senders' keys,
and a count of every refused handshake.

The receiver makes its own server key pair (the secret never leaves its process) and one client key pair per
sender; :class:`Endpoint` carries the address, the server's public key and one sender's pair to that sender
(through Ray). A peer without them fails the handshake: it is refused before any of its bytes are decoded, and the
refusal is counted (``refused_handshakes``). Every admitted message carries its sender's index as ZeroMQ's
``User-Id`` (:func:`sender_of`), so a sender cannot speak for another. Keys are never printed: :class:`Endpoint`'s
repr hides them.
"""
from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field

import zmq
from zmq.auth.thread import ThreadAuthenticator
from zmq.utils.monitor import parse_monitor_message

_zap_log = logging.getLogger(__name__ + ".zap")
_zap_log.setLevel(logging.WARNING)          # its debug lines would print client keys

HANDSHAKE_FAILURES = (zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL, zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL,
                      zmq.EVENT_HANDSHAKE_FAILED_AUTH)


@dataclass(frozen=True)
class Endpoint:
    """What a sender needs to reach a receiver: the address and, with Curve, the keys (z85 bytes)."""

    address: str
    """``tcp://host:port``."""
    server_key: bytes = field(default=b"", repr=False)
    """The receiver's public key; empty: no Curve (plain TCP)."""
    client_public: bytes = field(default=b"", repr=False)
    """The senders' public key, the one the receiver's ZAP handler admits."""
    client_secret: bytes = field(default=b"", repr=False)
    """The senders' secret key."""

    @property
    def curve(self) -> bool:
        """Whether this endpoint needs a Curve handshake."""
        return bool(self.server_key)

    def __str__(self) -> str:
        return self.address + (" (curve)" if self.curve else "")


class _KnownKeys:
    """ZAP credentials provider: admits the senders' client public keys (z85)."""

    def __init__(self, keys: list[bytes]) -> None:
        self.keys = set(keys)

    def callback(self, domain: str, key: bytes) -> bool:
        """Whether the z85 client ``key`` is one of the senders'."""
        return key in self.keys


class _SenderAuthenticator(ThreadAuthenticator):
    """A ZAP handler whose User-Id for an admitted client key is that sender's index."""

    def __init__(self, ctx: zmq.Context, index: dict[bytes, int]) -> None:
        super().__init__(ctx, log=_zap_log)
        self.index = index

    def curve_user_id(self, client_public_key: bytes) -> str:
        """The sender index of a (raw 32-byte) client key."""
        return str(self.index[zmq.utils.z85.encode(client_public_key)])


def sender_of(frame: object) -> int | None:
    """The sender index ZeroMQ attached to a received Curve frame (``User-Id``), or None without one."""
    try:
        return int(frame.get("User-Id"))  # type: ignore[attr-defined]
    except (AttributeError, zmq.ZMQError, TypeError, ValueError):
        return None


class CurveServer:
    """Makes ``sock`` (a fresh socket of ``ctx``, not yet bound) a Curve server with per-run keys and one client
    pair for each of ``senders`` senders, admits only those through a ZAP handler on ``ctx`` (one per context), and
    counts failed handshakes."""

    POLL_MS = 100
    """How often the refusal counter checks whether it should stop."""

    def __init__(self, ctx: zmq.Context, sock: zmq.Socket, senders: int = 1) -> None:
        server_public, server_secret = zmq.curve_keypair()
        self.clients = [zmq.curve_keypair() for _ in range(max(1, senders))]
        self.auth = _SenderAuthenticator(ctx, {public: i for i, (public, _) in enumerate(self.clients)})
        self.auth.start()
        self.auth.configure_curve_callback(domain="*", credentials_provider=_KnownKeys([p for p, _ in self.clients]))
        sock.curve_secretkey = server_secret
        sock.curve_publickey = server_public
        sock.curve_server = True
        monitor = sock.get_monitor_socket(zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
                                          | zmq.EVENT_HANDSHAKE_FAILED_AUTH | zmq.EVENT_MONITOR_STOPPED)
        self._sock = sock
        self._lock = threading.Lock()
        self._refused = 0
        self._stop = threading.Event()
        # Drained all the time by its own thread (the only user of the monitor socket from here on): left unread,
        # a few thousand refusals fill its queue and stall the receiving socket's I/O thread.
        self._counter = threading.Thread(target=self._count_refusals, args=(monitor,), daemon=True,
                                         name="curve-refusals")
        self._counter.start()
        self.server_public = server_public

    def _count_refusals(self, monitor: zmq.Socket) -> None:
        try:
            while not self._stop.is_set():
                if not monitor.poll(self.POLL_MS):
                    continue
                event = parse_monitor_message(monitor.recv_multipart())
                if event["event"] == zmq.EVENT_MONITOR_STOPPED:     # close() ended the monitoring
                    break
                if event["event"] in HANDSHAKE_FAILURES:
                    with self._lock:
                        self._refused += 1
        finally:
            monitor.close(linger=0)

    def endpoint(self, address: str, sender: int = 0) -> Endpoint:
        """The :class:`Endpoint` of ``address`` for sender ``sender`` (its own client pair)."""
        public, secret = self.clients[sender]
        return Endpoint(address, self.server_public, public, secret)

    @property
    def refused(self) -> int:
        """Handshakes refused so far (wrong or missing keys, another mechanism)."""
        with self._lock:
            return self._refused

    def close(self) -> None:
        """Stop the ZAP handler and the refusal counter."""
        self._stop.set()
        self._sock.disable_monitor()          # wakes the counter at once with EVENT_MONITOR_STOPPED
        self._counter.join(timeout=5 * self.POLL_MS / 1000)
        self.auth.stop()


def curve_client(sock: zmq.Socket, endpoint: Endpoint) -> None:
    """Make ``sock`` a Curve client of ``endpoint`` (before it connects); a no-op for a plain endpoint."""
    if not endpoint.curve:
        return
    sock.curve_serverkey = endpoint.server_key
    sock.curve_publickey = endpoint.client_public
    sock.curve_secretkey = endpoint.client_secret
