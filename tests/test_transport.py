"""Wire codec and ZeroMQ channel: exact round trips, fuzzed rejection, bounded queues."""
from __future__ import annotations

import dataclasses
import threading
import time

import msgpack
import numpy as np
import pytest
import zmq
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from distirl.transport import channel
from distirl.transport.auth import Endpoint, curve_client
from distirl.transport.channel import (
    FRAME_HEADROOM,
    FrameDecoder,
    TrajectoryReceiver,
    TrajectorySender,
    TransportConfig,
    fragment_message,
    message_limit,
)
from distirl.transport.wire import ALLOWED_DTYPES, Message, WireError, decode, encode
from distirl.types import Fragment

SHAPES = [(), (0,), (3,), (2, 0, 4), (5, 7), (2, 3, 4, 1)]


def make_fragment(t: int = 4, m: int = 3, obs_dim: int = 5, k: int = 2, discrete: bool = False,
                  version: int = 0, actor_id: int = 1, seq: int = 0) -> Fragment:
    rng = np.random.default_rng(seq)
    acts = rng.integers(0, 2, (t, m)).astype(np.int64) if discrete else rng.normal(size=(t, m, 2)).astype(np.float32)
    return Fragment(
        obs=rng.normal(size=(t, m, obs_dim)).astype(np.float32),
        next_obs=rng.normal(size=(t, m, obs_dim)).astype(np.float32),
        actions=acts, rewards=rng.normal(size=(t, m)).astype(np.float32),
        terminated=rng.random((t, m)) < 0.1, truncated=rng.random((t, m)) < 0.1,
        log_probs=rng.normal(size=(t, m)).astype(np.float32), values=rng.normal(size=(t, m)).astype(np.float32),
        episode_returns=rng.normal(size=k).astype(np.float32), episode_lengths=np.arange(k, dtype=np.int64),
        policy_version=version, actor_id=actor_id, seq=seq)


def as_bytes(frames: list) -> list[bytes]:
    return [bytes(f) for f in frames]


@pytest.mark.parametrize("dtype", ALLOWED_DTYPES)
@pytest.mark.parametrize("shape", SHAPES)
def test_round_trip_every_dtype_and_shape(dtype, shape):
    rng = np.random.default_rng(0)
    arr = np.asarray(rng.normal(size=shape) * 10).astype(dtype)
    msg = Message(kind="fragment", actor_id=3, seq=9, policy_version=2, arrays={"a": arr, "b": arr.T.copy()},
                  meta={"x": 1.5, "name": "w"})
    out = decode(as_bytes(encode(msg)))
    assert (out.kind, out.actor_id, out.seq, out.policy_version, out.meta) == ("fragment", 3, 9, 2, msg.meta)
    for name in ("a", "b"):
        assert out.arrays[name].dtype == np.dtype(dtype)
        assert out.arrays[name].shape == msg.arrays[name].shape
        np.testing.assert_array_equal(out.arrays[name], msg.arrays[name])


def test_non_contiguous_arrays_are_sent_in_logical_order():
    arr = np.arange(12, dtype=np.float32).reshape(3, 4)[:, ::2]
    out = decode(as_bytes(encode(Message("fragment", 0, 0, 0, {"a": arr}))))
    np.testing.assert_array_equal(out.arrays["a"], arr)


def test_encode_refuses_object_arrays():
    with pytest.raises(WireError, match="dtype"):
        encode(Message("fragment", 0, 0, 0, {"a": np.array([object()])}))


def _header(**changes) -> bytes:
    h = {"v": 1, "kind": "fragment", "actor_id": 0, "seq": 0, "policy_version": 0,
         "arrays": [["a", "float32", [2]]], "meta": {}}
    h.update(changes)
    return msgpack.packb(h)


@pytest.mark.parametrize("frames, reason", [
    ([], "empty"),
    ([b"\xc1garbage"], "bad_header"),
    ([_header(v=2), b"\0" * 8], "bad_version"),
    ([_header(kind="pickle"), b"\0" * 8], "bad_kind"),
    ([_header(arrays=[["a", "object", [2]]]), b"\0" * 8], "bad_dtype"),
    ([_header(), b"\0" * 7], "size_mismatch"),
    ([_header()], "frame_count"),
    ([_header(actor_id=-1), b"\0" * 8], "bad_header"),
    ([_header(arrays=[["a", "float32", [-2]]]), b"\0" * 8], "bad_header"),
    ([_header(arrays=[["a", "float32", [2**39, 2**39, 0]]]), b""], "too_large"),   # empty, yet absurd dims
    ([_header(v=True), b"\0" * 8], "bad_version"),
    ([_header(v=1.0), b"\0" * 8], "bad_version"),
])
def test_malformed_messages_are_rejected_with_a_reason(frames, reason):
    with pytest.raises(WireError) as info:
        decode(frames)
    assert info.value.reason == reason


def test_size_limit_is_enforced():
    frames = as_bytes(encode(Message("fragment", 0, 0, 0, {"a": np.zeros(1000, np.float64)})))
    with pytest.raises(WireError) as info:
        decode(frames, max_bytes=4000)
    assert info.value.reason == "too_large"


VALID = as_bytes(encode(fragment_message(make_fragment())))


def _mutate(data: st.DataObject) -> list[bytes]:
    frames = list(VALID)
    choice = data.draw(st.integers(0, 4))
    if choice == 0:  # random frame list
        return data.draw(st.lists(st.binary(max_size=64), max_size=12))
    if choice == 1:  # truncate a frame
        i = data.draw(st.integers(0, len(frames) - 1))
        frames[i] = frames[i][: data.draw(st.integers(0, max(0, len(frames[i]) - 1)))]
    elif choice == 2:  # flip bytes anywhere
        i = data.draw(st.integers(0, len(frames) - 1))
        if frames[i]:
            buf = bytearray(frames[i])
            for _ in range(data.draw(st.integers(1, 4))):
                buf[data.draw(st.integers(0, len(buf) - 1))] = data.draw(st.integers(0, 255))
            frames[i] = bytes(buf)
    elif choice == 3:  # drop or duplicate frames
        i = data.draw(st.integers(0, len(frames) - 1))
        frames = frames[:i] + frames[i + 1:] if data.draw(st.booleans()) else frames + [frames[i]]
    else:  # a well-formed header with arbitrary field values
        h = msgpack.unpackb(frames[0])
        key = data.draw(st.sampled_from(sorted(h)))
        h[key] = data.draw(st.one_of(st.integers(-5, 2**40), st.text(max_size=5), st.none(),
                                     st.lists(st.integers(-2**31, 2**31), max_size=3), st.just(h[key])))
        frames[0] = msgpack.packb(h)
    return frames


@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_fuzzed_frames_are_decoded_exactly_or_rejected(data):
    frames = _mutate(data)
    decoder = FrameDecoder()
    try:
        msg = decode(frames)
    except WireError:
        assert decoder.accept(frames) is None and decoder.num_rejected == 1
        return
    # Accepted: every array must equal the bytes it was decoded from.
    for (name, _dtype, shape), frame in zip(msgpack.unpackb(frames[0])["arrays"], frames[1:]):
        assert msg.arrays[name].tobytes() == frame
        assert msg.arrays[name].shape == tuple(shape)
    decoder.accept(frames)  # never raises, whether or not the arrays form a fragment
    assert decoder.received + decoder.num_rejected == 1


def test_fragment_survives_the_socket_and_garbage_is_counted():
    receiver = TrajectoryReceiver()
    sender = TrajectorySender(receiver.endpoint)
    try:
        sender.send_frames([b"not msgpack", b"x"])
        frag = make_fragment(discrete=True, version=7, seq=3)
        sender.send(frag)
        got = None
        deadline = time.time() + 5
        while got is None and time.time() < deadline:
            got = receiver.recv(200)
        assert got is not None and got.policy_version == 7 and got.seq == 3
        for name, arr in frag.arrays().items():
            np.testing.assert_array_equal(getattr(got, name), arr)
        assert receiver.decoder.rejected["bad_header"] == 1
    finally:
        sender.close()
        receiver.close()


def test_full_queue_blocks_the_sender_instead_of_growing():
    cfg = TransportConfig(sndhwm=1, rcvhwm=2, send_timeout_ms=300)
    receiver = TrajectoryReceiver(config=cfg)
    sender = TrajectorySender(receiver.endpoint, cfg)
    big = make_fragment(t=64, m=16, obs_dim=256)  # ~2 MB: beyond what socket buffers absorb
    sent = 0
    try:
        with pytest.raises(zmq.Again):
            for _ in range(50):
                sender.send(big)
                sent += 1
        assert sent < 50
        taken = 0
        while receiver.recv(500) is not None:
            taken += 1
        assert taken == sent  # nothing lost: what was queued arrives
    finally:
        sender.close()
        receiver.close()


def test_a_blocked_send_gives_up_when_interrupted_and_drops_only_that_fragment():
    cfg = TransportConfig(sndhwm=1, rcvhwm=2, send_timeout_ms=60_000)
    receiver = TrajectoryReceiver(config=cfg)
    sender = TrajectorySender(receiver.endpoint, cfg)
    big = make_fragment(t=64, m=16, obs_dim=256)  # ~2 MB: the queue fills after a few
    leave = threading.Event()
    try:
        sizes, blocked_at = [], None
        threading.Timer(1.0, leave.set).start()
        for _ in range(50):
            t0 = time.monotonic()
            sizes.append(sender.send(big, interrupted=leave.is_set))
            if sizes[-1] == 0:
                blocked_at = time.monotonic() - t0
                break
        assert sizes[-1] == 0 and all(n > 0 for n in sizes[:-1]) and len(sizes) < 50
        assert blocked_at is not None and blocked_at < 5.0      # far inside the 60 s send timeout
        taken = 0
        while receiver.recv(500) is not None:
            taken += 1
        assert taken == len(sizes) - 1                            # everything sent arrives, the dropped one not
    finally:
        sender.close()
        receiver.close()


def _recv_within(receiver, seconds: float):
    deadline = time.time() + seconds
    while time.time() < deadline:
        got = receiver.recv(100)
        if got is not None:
            return got
    return None


def test_curve_admits_the_run_key_and_refuses_and_counts_the_rest():
    receiver = TrajectoryReceiver()                       # Curve is on by default
    assert receiver.endpoint.curve and "curve" in str(receiver.endpoint)
    assert receiver.endpoint.server_key.decode() not in repr(receiver.endpoint)    # no key in logs
    honest = TrajectorySender(receiver.endpoint)
    keyless = TrajectorySender(receiver.endpoint.address)                        # a foreign process
    forged = TrajectorySender(Endpoint(receiver.endpoint.address, receiver.endpoint.server_key,
                                       *zmq.curve_keypair()))                   # knows the server, not the client key
    try:
        for sender in (keyless, forged):
            sender.send_frames(encode(fragment_message(make_fragment(seq=99))))
        honest.send(make_fragment(seq=1))
        got = _recv_within(receiver, 5)
        assert got is not None and got.seq == 1
        assert _recv_within(receiver, 1) is None                                  # nothing else got through
        assert receiver.decoder.received == 1 and receiver.decoder.num_rejected == 0
        assert receiver.refused >= 2                                              # both refused at the handshake
    finally:
        for sock in (keyless, forged):
            sock._sock.close(linger=0)
        honest.close()
        receiver.close()


def test_a_frame_over_the_limit_is_refused_before_it_is_buffered():
    frag = make_fragment(t=16, m=4, obs_dim=64)
    limit = message_limit(TransportConfig(), 20_000)
    receiver = TrajectoryReceiver(max_bytes=limit)
    sender = TrajectorySender(receiver.endpoint)
    try:
        assert sum(a.nbytes for a in frag.arrays().values()) < limit
        big = np.zeros(limit + FRAME_HEADROOM, np.uint8)
        sender.send_message(Message("fragment", 1, 0, 0, {"x": big}))           # ZeroMQ drops this peer
        time.sleep(0.3)
        sender.close()
        sender = TrajectorySender(receiver.endpoint)
        sender.send(frag)
        got = _recv_within(receiver, 5)
        assert got is not None and got.seq == frag.seq and receiver.decoder.received == 1
    finally:
        sender.close()
        receiver.close()


def _insider(receiver) -> zmq.Socket:
    """A raw PUSH socket with sender 0's keys: it may send any frames at all."""
    sock = zmq.Context.instance().socket(zmq.PUSH)
    curve_client(sock, receiver.endpoint)
    sock.connect(receiver.address)
    return sock


def test_a_frame_just_under_the_limit_is_rejected_and_counted_and_the_peer_kept():
    receiver = TrajectoryReceiver(max_bytes=1 << 20)
    sock = _insider(receiver)
    try:
        n = (1 << 20) - 1                       # with the header over the limit; with Curve's framing over it too
        sock.send_multipart([_header(arrays=[["x", "uint8", [n]]]), bytes(n)])
        sock.send_multipart(VALID)
        got = _recv_within(receiver, 5)
        assert got is not None and receiver.decoder.rejected["too_large"] == 1
    finally:
        sock.close(linger=0)
        receiver.close()


def test_recv_returns_within_its_timeout_when_the_message_polled_is_gone(monkeypatch):
    # with no headroom, Curve's framing takes this frame over ZeroMQ's limit after poll has seen it arrive
    monkeypatch.setattr(channel, "FRAME_HEADROOM", 0)
    receiver = TrajectoryReceiver(max_bytes=1 << 20)
    sock = _insider(receiver)
    try:
        n = (1 << 20) - 1
        sock.send_multipart([_header(arrays=[["x", "uint8", [n]]]), bytes(n)])
        assert receiver.poll(2000)
        result: list = []
        waiter = threading.Thread(target=lambda: result.append(receiver.recv(500)), daemon=True)
        waiter.start()
        waiter.join(2.0)
        blocked = waiter.is_alive()
        if blocked:                          # a blocking read waits for the next message: give it one, then fail
            sock.send_multipart(VALID)
            waiter.join(5.0)
        assert not blocked and result == [None]
    finally:
        sock.close(linger=0)
        receiver.close()


@pytest.mark.parametrize("frames, reason", [
    ([b""] * 20_000, "frame_count"),                                 # endless empty frames
    ([b"\0" * 60_000] * 40, "too_large"),                           # each frame small, 2.4 MB in all
])
def test_a_message_of_too_many_frames_or_bytes_is_let_go_and_counted(frames, reason):
    receiver = TrajectoryReceiver(max_bytes=1 << 20)
    sock = _insider(receiver)
    try:
        sock.send_multipart([_header(), *frames])
        sock.send_multipart(VALID)
        got = _recv_within(receiver, 5)
        assert got is not None and receiver.decoder.rejected[reason] == 1
        assert receiver.decoder.received == 1
    finally:
        sock.close(linger=0)
        receiver.close()


def test_a_flood_of_keyless_handshakes_neither_stalls_the_receiver_nor_goes_uncounted():
    """Refusals are counted by a thread of their own: left unread, a few thousand of them stalled the socket."""
    import socket

    receiver = TrajectoryReceiver()
    sender = TrajectorySender(receiver.endpoint)
    host, port = receiver.address[len("tcp://"):].rsplit(":", 1)
    greeting = b"\xff" + b"\0" * 8 + b"\x7f\x03\x00" + b"NULL".ljust(20, b"\0") + b"\0" * 32   # ZMTP 3.0, no keys
    try:
        for _ in range(30):                                   # 3,000 handshakes, 100 at a time
            peers = [socket.create_connection((host, int(port)), timeout=2) for _ in range(100)]
            for peer in peers:
                peer.sendall(greeting)
            time.sleep(0.1)
            for peer in peers:
                peer.close()
        sender.send(make_fragment(seq=5))
        got = _recv_within(receiver, 5)
        assert got is not None and got.seq == 5
        deadline = time.monotonic() + 5
        while receiver.refused < 2_500 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert receiver.refused >= 2_500
    finally:
        sender.close()
        receiver.close()


def test_message_limit_is_derived_from_the_expected_size_unless_configured():
    assert message_limit(TransportConfig(), 1000) == 4 * 1000 + 64 * 1024
    assert message_limit(TransportConfig(max_message_bytes=123), 1000) == 123


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmRSS")) / 1024


@pytest.mark.slow
def test_a_stalled_receiver_blocks_the_sender_without_growing_memory_or_losing_data():
    import threading

    cfg = TransportConfig(send_timeout_ms=30_000)
    receiver = TrajectoryReceiver(config=cfg)
    sender = TrajectorySender(receiver.endpoint, cfg)
    template = make_fragment(t=64, m=8, obs_dim=64)                 # about 0.3 MB a message
    sent: list[int] = []

    def push() -> None:
        for seq in range(400):
            sender.send(dataclasses.replace(template, seq=seq))
            sent.append(seq)

    try:
        before = _rss_mb()
        pusher = threading.Thread(target=push, daemon=True)
        pusher.start()
        time.sleep(8.0)                                               # the receiver stalls
        stalled_at, during = len(sent), _rss_mb()
        print(f"stalled after {stalled_at} messages, RSS +{during - before:.1f} MB")
        assert stalled_at < 60 and during - before < 50, (stalled_at, during - before)   # blocked, not buffering
        got = []
        deadline = time.time() + 60
        while len(got) < 400 and time.time() < deadline:
            frag = receiver.recv(500)
            if frag is not None:
                got.append(frag.seq)
        pusher.join(timeout=10)
        assert got == list(range(400))                                # nothing lost, nothing duplicated, in order
    finally:
        sender.close()
        receiver.close()


def test_each_sender_has_its_own_keys_and_is_named_on_its_messages():
    receiver = TrajectoryReceiver(senders=2)
    first, second = TrajectorySender(receiver.endpoint_for(0)), TrajectorySender(receiver.endpoint_for(1))
    try:
        assert receiver.endpoint_for(0).client_public != receiver.endpoint_for(1).client_public
        seen = {}
        for sender, seq in ((second, 5), (first, 6)):
            sender.send(make_fragment(seq=seq))
            got = _recv_within(receiver, 5)
            seen[got.seq] = receiver.last_sender
        assert seen == {5: 1, 6: 0}
    finally:
        first.close()
        second.close()
        receiver.close()
