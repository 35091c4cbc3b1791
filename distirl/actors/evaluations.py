"""Evaluations during an RL run: the best return logged so far, and the evaluations the driver loop asks for (on
the learner, or on an evaluation actor while training goes on) with the state of the best one kept in ``best.pt``."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Protocol

from distirl.lifecycle import write_atomic


class EvaluatingBackend(Protocol):
    """What :class:`Evaluations` asks of a backend (the runner's ``Backend``)."""

    def evaluate(self, episodes: int | None = None) -> float: ...
    def evaluate_async(self, episodes: int | None = None) -> Any: ...
    def evaluation_result(self, handle: Any, wait: bool = False) -> tuple[int, float] | None: ...
    def state(self) -> bytes: ...


def best_logged_eval(rows: list[dict[str, Any]]) -> tuple[float, tuple[int, int]]:
    """The best ``eval_return`` in logged metric rows and the (env steps, policy version) of the evaluated policy;
    -inf if none."""
    best, at = -math.inf, (0, 0)
    for row in rows:
        value = row.get("eval_return")
        if isinstance(value, (int, float)) and math.isfinite(value) and value > best:
            best, at = float(value), (int(row.get("eval_env_steps") or row.get("env_steps") or 0),
                                      int(row.get("eval_policy_version") or row.get("policy_version") or 0))
    return best, at



class Evaluations:
    """Evaluations during training: on the learner, which waits, or (a backend with an evaluation actor) on that
    actor while training goes on, one at a time. Keeps the best return and ``best.pt``, the state it came from."""

    def __init__(self, backend: EvaluatingBackend, best_path: Path, best: float, best_at: tuple[int, int]) -> None:
        self.backend, self.best_path = backend, best_path
        self.best, self.best_at = best, best_at
        self.asynchronous = getattr(backend, "evaluator", None) is not None
        self.pending: tuple[Any, int, bytes] | None = None
        self._result: tuple[float, int, int] | None = None    # the learner's last evaluation, not yet collected

    def request(self, version: int, env_steps: int) -> None:
        """Evaluate the weights just broadcast (``version``, at ``env_steps``), unless one is still running."""
        if not self.asynchronous:
            self._result = (self.backend.evaluate(), version, env_steps)
            self.note(self._result[0], env_steps, version)
        elif self.pending is None:
            self.pending = (self.backend.evaluate_async(), env_steps, self.backend.state())

    def collect(self, wait: bool = False) -> tuple[float, int, int] | None:
        """``(return, policy version, env steps)`` of an evaluation that finished since the last call, else None;
        the env steps are those of the evaluated policy (an asynchronous result arrives some updates later)."""
        if not self.asynchronous:
            result, self._result = self._result, None
            return result
        if self.pending is None:
            return None
        handle, env_steps, state = self.pending
        got = self.backend.evaluation_result(handle, wait=wait)
        if got is None:
            return None
        self.pending = None
        version, value = got
        self.note(value, env_steps, version, state)
        return value, version, env_steps

    def note(self, value: float, env_steps: int, version: int, state: bytes | None = None) -> None:
        """Keep ``value`` (and the learner's state, or ``state``) when it is the best so far."""
        if value > self.best:
            self.best, self.best_at = value, (env_steps, version)
            write_atomic(self.best_path, state if state is not None else self.backend.state())
