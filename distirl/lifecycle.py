"""How a run ends and what it leaves: SIGINT / SIGTERM become an :class:`Interrupted` exception (so the driver
can stop its workers and write a last checkpoint), and checkpoints are written atomically with the previous one
kept."""
from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
"""Shell convention: 128 + the signal number."""


class Interrupted(KeyboardInterrupt):
    """The run was asked to stop by ``signum``; ``summary`` holds what the driver knew when it stopped."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"stopped by {signal.Signals(signum).name}")
        self.signum = signum
        self.exit_code = EXIT_CODES.get(signum, 128 + signum)
        self.summary: dict[str, Any] = {}


_last_signal: int = signal.SIGINT
"""The last signal :func:`_raise` saw in this process (SIGINT before any: Python's default handler's)."""


def _raise(signum: int, frame: Any) -> None:
    global _last_signal
    _last_signal = signum
    raise Interrupted(signum)


def as_interrupted(exc: KeyboardInterrupt) -> Interrupted:
    """``exc`` as an :class:`Interrupted`. A signal that lands while the driver waits in ``ray.get`` reaches it as a
    plain ``KeyboardInterrupt``: Ray checks for signals inside the wait and raises its own exception in place of the
    one the handler raised. That signal is the last one the handler saw (SIGINT when it saw none: Python's default
    handler)."""
    return exc if isinstance(exc, Interrupted) else Interrupted(_last_signal)


def raise_on_signals() -> None:
    """Make SIGINT and SIGTERM raise :class:`Interrupted` in the main thread (a no-op in other threads)."""
    with contextlib.suppress(ValueError):          # signal handlers can only be set in the main thread
        for signum in EXIT_CODES:
            signal.signal(signum, _raise)


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """Within the block SIGINT and SIGTERM raise :class:`Interrupted`; the previous handlers come back after."""
    try:
        previous = {s: signal.getsignal(s) for s in EXIT_CODES}
    except ValueError:
        previous = {}
    raise_on_signals()
    try:
        yield
    finally:
        with contextlib.suppress(ValueError, TypeError):
            for signum, handler in previous.items():
                signal.signal(signum, handler)


def previous_path(path: Path) -> Path:
    """Where :func:`write_atomic` keeps the file ``path`` replaced (``last.pt`` -> ``last.prev.pt``)."""
    return path.with_name(f"{path.stem}.prev{path.suffix}")


def write_atomic(path: str | Path, data: bytes, *, keep_previous: bool = True) -> Path:
    """Write ``data`` to ``path`` through a flushed temporary file and a rename, so a reader sees the old file or
    the whole new one, never a part; the replaced file is kept at :func:`previous_path`."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    if keep_previous and path.exists():
        os.replace(path, previous_path(path))
    os.replace(tmp, path)
    return path
