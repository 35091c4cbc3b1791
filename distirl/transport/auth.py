"""CurveZMQ on the trajectory stream: keys made per receiver, a ZAP handler that admits one client key, and a
count of every refused handshake.

The receiver makes its own server key pair (the secret never leaves its process) and one client key pair for its
senders; :class:`Endpoint` carries the address, the server's public key and the client pair to the senders
(through Ray). A peer without them fails the handshake: it is refused before any of its bytes are decoded, and the
refusal is counted (``refused_handshakes``). Keys are never printed: :class:`Endpoint`'s repr hides them.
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


class _OneKey:
    """ZAP credentials provider: admits exactly one client public key."""

    def __init__(self, key: bytes) -> None:
        self.key = key

    def callback(self, domain: str, key: bytes) -> bool:
        """Whether the z85 client ``key`` is the admitted one."""
        return key == self.key


class CurveServer:
    """Makes ``sock`` (a fresh socket of ``ctx``, not yet bound) a Curve server with per-run keys, admits only its
    own client key through a ZAP handler on ``ctx`` (one per context), and counts failed handshakes."""

    def __init__(self, ctx: zmq.Context, sock: zmq.Socket) -> None:
        server_public, server_secret = zmq.curve_keypair()
        client_public, client_secret = zmq.curve_keypair()
        self.auth = ThreadAuthenticator(ctx, log=_zap_log)
        self.auth.start()
        self.auth.configure_curve_callback(domain="*", credentials_provider=_OneKey(client_public))
        sock.curve_secretkey = server_secret
        sock.curve_publickey = server_public
        sock.curve_server = True
        self._monitor = sock.get_monitor_socket(zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL
                                                | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
                                                | zmq.EVENT_HANDSHAKE_FAILED_AUTH)
        self._lock = threading.Lock()
        self._refused = 0
        self.keys = (server_public, client_public, client_secret)

    def endpoint(self, address: str) -> Endpoint:
        """The :class:`Endpoint` of ``address`` with this server's keys."""
        server_public, client_public, client_secret = self.keys
        return Endpoint(address, server_public, client_public, client_secret)

    @property
    def refused(self) -> int:
        """Handshakes refused so far (wrong or missing keys, another mechanism)."""
        with self._lock:
            while self._monitor.poll(0):
                event = parse_monitor_message(self._monitor.recv_multipart())
                if event["event"] in HANDSHAKE_FAILURES:
                    self._refused += 1
            return self._refused

    def close(self) -> None:
        """Stop the ZAP handler and the monitor."""
        self._monitor.close(linger=0)
        self.auth.stop()


def curve_client(sock: zmq.Socket, endpoint: Endpoint) -> None:
    """Make ``sock`` a Curve client of ``endpoint`` (before it connects); a no-op for a plain endpoint."""
    if not endpoint.curve:
        return
    sock.curve_serverkey = endpoint.server_key
    sock.curve_publickey = endpoint.client_public
    sock.curve_secretkey = endpoint.client_secret
