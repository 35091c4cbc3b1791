"""Wire format: one msgpack header frame, then one raw frame per array. No pickle, ever.

Header (a msgpack map)::

    {"v": SCHEMA_VERSION, "kind": str, "actor_id": int, "seq": int, "policy_version": int,
     "arrays": [[name, dtype, shape], ...], "meta": {str: int | float | str | bool}}

Decoding checks the header's keys and types, each dtype against an allow-list, each frame's size
against dtype x shape, every shape (zero-sized ones too, with their zeros read as ones) and the total size
against a limit; anything else raises :class:`WireError` with a short ``reason`` used for counting.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from distirl.types import Rejection

SCHEMA_VERSION = 1
KINDS = ("fragment", "episode", "heartbeat")
ALLOWED_DTYPES = ("bool", "int8", "uint8", "int16", "int32", "int64", "float16", "float32", "float64")
MAX_ARRAYS = 64
MAX_NDIM = 8
MAX_HEADER_BYTES = 64 * 1024
DEFAULT_MAX_BYTES = 256 * 1024 * 1024
_HEADER_KEYS = {"v", "kind", "actor_id", "seq", "policy_version", "arrays", "meta"}


class WireError(Rejection):
    """A message that does not follow the wire format."""


@dataclass(frozen=True)
class Message:
    """A decoded message: header fields plus its arrays (read-only views of the received frames)."""

    kind: str
    actor_id: int
    seq: int
    policy_version: int
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)


def encode(message: Message) -> list[Any]:
    """Frames for ``message``: the header, then each array's buffer (C-contiguous, zero-copy)."""
    if message.kind not in KINDS:
        raise WireError("bad_kind", f"kind {message.kind!r} not in {KINDS}")
    specs, frames = [], []
    for name, arr in message.arrays.items():
        arr = np.asarray(arr)
        if not arr.flags.c_contiguous:
            arr = arr.copy(order="C")
        if arr.dtype.name not in ALLOWED_DTYPES:
            raise WireError("bad_dtype", f"array {name!r} has dtype {arr.dtype.name}, allowed {ALLOWED_DTYPES}")
        specs.append([name, arr.dtype.name, list(arr.shape)])
        frames.append(memoryview(arr.reshape(-1).view(np.uint8)) if arr.size else b"")
    header = {
        "v": SCHEMA_VERSION, "kind": message.kind, "actor_id": int(message.actor_id),
        "seq": int(message.seq), "policy_version": int(message.policy_version),
        "arrays": specs, "meta": dict(message.meta),
    }
    return [msgpack.packb(header, use_bin_type=True), *frames]


def _int(header: Mapping[str, Any], key: str) -> int:
    v = header.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise WireError("bad_header", f"header field {key!r} must be a non-negative int, got {v!r}")
    return v


def _buffer(frame: Any) -> memoryview:
    buf = getattr(frame, "buffer", frame)  # zmq.Frame exposes .buffer
    try:
        return memoryview(buf).cast("B")
    except TypeError as exc:
        raise WireError("bad_frame", f"frame is not a byte buffer: {exc}") from None


def decode(frames: Sequence[Any], *, max_bytes: int = DEFAULT_MAX_BYTES) -> Message:
    """Parse and check ``frames``; arrays are zero-copy ``np.frombuffer`` views."""
    if not frames:
        raise WireError("empty", "no frames")
    head = _buffer(frames[0])
    if len(head) > MAX_HEADER_BYTES:
        raise WireError("too_large", f"header of {len(head)} bytes exceeds {MAX_HEADER_BYTES}")
    try:
        header = msgpack.unpackb(head, raw=False, strict_map_key=True, max_bin_len=0, max_ext_len=0)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise WireError("bad_header", f"header is not msgpack: {type(exc).__name__}") from None
    if not isinstance(header, dict) or set(header) != _HEADER_KEYS:
        keys = sorted(header) if isinstance(header, dict) else type(header).__name__
        raise WireError("bad_header", f"header keys {keys}, expected {sorted(_HEADER_KEYS)}")
    if type(header["v"]) is not int or header["v"] != SCHEMA_VERSION:
        raise WireError("bad_version", f"schema version {header['v']!r}, expected {SCHEMA_VERSION}")
    if header["kind"] not in KINDS:
        raise WireError("bad_kind", f"kind {header['kind']!r} not in {KINDS}")
    actor_id, seq, version = _int(header, "actor_id"), _int(header, "seq"), _int(header, "policy_version")
    meta = header["meta"]
    if not isinstance(meta, dict) or not all(
        isinstance(k, str) and isinstance(v, (int, float, str, bool)) for k, v in meta.items()
    ):
        raise WireError("bad_header", "meta must map str to int, float, str or bool")
    specs = header["arrays"]
    if not isinstance(specs, list) or len(specs) > MAX_ARRAYS:
        raise WireError("bad_header", f"arrays must be a list of at most {MAX_ARRAYS} specs")
    if len(frames) != len(specs) + 1:
        raise WireError("frame_count", f"{len(frames) - 1} array frames for {len(specs)} specs")
    arrays: dict[str, np.ndarray] = {}
    total = len(head)
    for spec, frame in zip(specs, frames[1:]):
        name, dtype, shape = _spec(spec)
        if name in arrays:
            raise WireError("bad_header", f"array {name!r} appears twice")
        itemsize = np.dtype(dtype).itemsize
        if math.prod(max(n, 1) for n in shape) * itemsize > max_bytes:   # zero-sized arrays too: no huge dims
            raise WireError("too_large", f"array {name!r}: shape {list(shape)} exceeds the limit of {max_bytes} bytes")
        buf = _buffer(frame)
        expected = math.prod(shape) * itemsize
        if len(buf) != expected:
            raise WireError("size_mismatch",
                            f"array {name!r}: {len(buf)} bytes, header says {dtype}{shape} = {expected}")
        total += expected
        if total > max_bytes:
            raise WireError("too_large", f"message exceeds the limit of {max_bytes} bytes")
        arr = np.frombuffer(buf, dtype=dtype) if expected else np.empty(0, dtype=dtype)
        try:
            arrays[name] = arr.reshape(shape)
        except ValueError as exc:   # not expected after the checks above; never let it escape as a crash
            raise WireError("bad_shape", f"array {name!r}: {exc}") from None
    return Message(kind=header["kind"], actor_id=actor_id, seq=seq, policy_version=version,
                   arrays=arrays, meta=meta)


def _spec(spec: Any) -> tuple[str, str, tuple[int, ...]]:
    if not (isinstance(spec, list) and len(spec) == 3):
        raise WireError("bad_header", f"array spec must be [name, dtype, shape], got {spec!r:.80}")
    name, dtype, shape = spec
    if not isinstance(name, str) or not name:
        raise WireError("bad_header", f"array name must be a non-empty string, got {name!r:.40}")
    if dtype not in ALLOWED_DTYPES:
        raise WireError("bad_dtype", f"array {name!r}: dtype {dtype!r:.40} not in {ALLOWED_DTYPES}")
    if not (isinstance(shape, list) and len(shape) <= MAX_NDIM
            and all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2**40 for s in shape)):
        raise WireError("bad_header", f"array {name!r}: shape must be at most {MAX_NDIM} non-negative ints")
    return name, dtype, tuple(shape)


def pack(messages: Sequence[Message]) -> np.ndarray:
    """Several messages in one uint8 buffer (for a collective that moves bytes): per message its frame count and
    frame lengths (little-endian uint64), then the frames."""
    sizes: list[int] = []
    frames: list[Any] = []
    for m in messages:
        fs = encode(m)
        sizes.append(len(fs))
        sizes.extend(len(memoryview(f).cast("B")) for f in fs)
        frames.extend(fs)
    index = np.array([len(messages), *sizes], "<u8").view(np.uint8)
    return np.concatenate([index, *(np.frombuffer(memoryview(f).cast("B"), np.uint8) for f in frames)])


def unpack(buffer: np.ndarray, *, max_bytes: int = DEFAULT_MAX_BYTES) -> list[Message]:
    """The messages of :func:`pack`, each checked as :func:`decode` checks one; a buffer that does not add up
    raises :class:`WireError` (``bad_pack``)."""
    buf = np.ascontiguousarray(buffer, np.uint8)

    def word(i: int) -> int:
        if 8 * (i + 1) > len(buf):
            raise WireError("bad_pack", f"index word {i} beyond a buffer of {len(buf)} bytes")
        return int(buf[8 * i:8 * (i + 1)].view("<u8")[0])

    count, i, lengths = word(0), 1, []
    for _ in range(count):
        n = word(i)
        if not 1 <= n <= MAX_ARRAYS + 1:
            raise WireError("bad_pack", f"a message of {n} frames")
        lengths.append([word(i + 1 + k) for k in range(n)])
        i += 1 + n
    offset, out = 8 * i, []
    for frame_lengths in lengths:
        frames = []
        for n in frame_lengths:
            if offset + n > len(buf):
                raise WireError("bad_pack", f"frames run past the end of a buffer of {len(buf)} bytes")
            frames.append(buf[offset:offset + n].data)
            offset += n
        out.append(decode(frames, max_bytes=max_bytes))
    if offset != len(buf):
        raise WireError("bad_pack", f"{len(buf) - offset} bytes left over")
    return out
