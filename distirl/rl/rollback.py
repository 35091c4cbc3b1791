"""Rolling back a learner update that went non-finite: the second defence behind the admission gate.

Finite data can still overflow inside an update (``exp`` of a log-ratio in float32, a loss squared past 3.4e38), and
one such update leaves NaN in every parameter and optimiser moment for good. :class:`UpdateGuard` snapshots the state
an update may change before it starts and, when the update's losses or the resulting state are not finite (or the
update raised while the state was not), puts that state back bit for bit, counts it and logs one warning; the caller
goes on with the next batch. Both learners (:mod:`distirl.rl.learner`, :mod:`distirl.rl.offpolicy`) declare their
state as ``(get, set)`` pairs over their checkpoint contracts, so every algorithm is covered the same way.
"""
from __future__ import annotations

import copy
import logging
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

log = logging.getLogger(__name__)

StatePart = tuple[Callable[[], Any], Callable[[Any], None]]
"""``(get, set)``: ``get()`` returns a tree (dicts, lists, tensors, arrays, scalars) that may alias live state;
``set(tree)`` restores what ``get`` returned."""


def clone_tree(x: Any) -> Any:
    """A copy of ``x`` that shares no tensor or array with it."""
    if isinstance(x, torch.Tensor):
        return x.detach().clone()
    if isinstance(x, np.ndarray):
        return x.copy()
    if isinstance(x, dict):
        return type(x)((k, clone_tree(v)) for k, v in x.items())
    if isinstance(x, (list, tuple)):
        return type(x)(clone_tree(v) for v in x)
    return copy.deepcopy(x)


def tree_finite(x: Any) -> bool:
    """No NaN or infinity in the floating-point leaves of ``x`` (tensors, arrays, Python floats)."""
    if isinstance(x, torch.Tensor):
        return not x.is_floating_point() or bool(torch.isfinite(x).all())
    if isinstance(x, np.ndarray):
        return not np.issubdtype(x.dtype, np.floating) or bool(np.isfinite(x).all())
    if isinstance(x, float):
        return math.isfinite(x)
    if isinstance(x, dict):
        return all(tree_finite(v) for v in x.values())
    if isinstance(x, (list, tuple)):
        return all(tree_finite(v) for v in x)
    return True


@dataclass
class GuardedUpdate:
    """One update under :meth:`UpdateGuard.update`: the caller reports its ``losses``; afterwards ``rolled_back``
    says whether the state was put back, and ``error`` holds the exception a non-finite state raised, if any."""

    losses: Mapping[str, Any] = field(default_factory=dict)
    rolled_back: bool = False
    error: BaseException | None = None


class UpdateGuard:
    """Snapshots ``parts`` before an update and restores them when the update ends non-finite.

    ``parts`` is everything the update may change (networks, optimiser states, normaliser statistics, a reward
    learner), by name; ``checked`` names the parts whose state must be finite after the update (their ``get`` is
    called again then). ``count`` is the number of updates rolled back so far (``nonfinite_updates``).
    """

    def __init__(self, parts: Mapping[str, StatePart], checked: Sequence[str]) -> None:
        unknown = set(checked) - set(parts)
        if unknown:
            raise ValueError(f"UpdateGuard: checked parts {sorted(unknown)} are not among {sorted(parts)}")
        self.parts, self.checked = dict(parts), tuple(checked)
        self.count = 0

    def snapshot(self) -> dict[str, Any]:
        """Copies of every part's state."""
        return {name: clone_tree(get()) for name, (get, _) in self.parts.items()}

    def restore(self, snapshot: Mapping[str, Any]) -> None:
        """Put every part back to ``snapshot``."""
        for name, (_, put) in self.parts.items():
            put(snapshot[name])

    def state_finite(self) -> bool:
        """The checked parts hold no NaN or infinity."""
        return all(tree_finite(self.parts[name][0]()) for name in self.checked)

    @contextmanager
    def update(self, what: str = "update") -> Iterator[GuardedUpdate]:
        """Run one update in the ``with`` block, which sets ``.losses`` on what it yields. The state is rolled back
        (and counted, and logged) when a loss or the checked state is not finite at the end, or when the block
        raised ValueError, RuntimeError or FloatingPointError while the checked state was not finite (a
        distribution built from NaN parameters); any other exception passes through untouched."""
        before = self.snapshot()
        step = GuardedUpdate()
        try:
            yield step
        except (ValueError, RuntimeError, FloatingPointError) as exc:
            if self.state_finite():
                raise
            step.error = exc
        if step.error is None and tree_finite(dict(step.losses)) and self.state_finite():
            return
        self.restore(before)
        self.count += 1
        step.rolled_back = True
        bad = sorted(k for k, v in step.losses.items() if not tree_finite(v))
        cause = f"raised {step.error!r:.200}" if step.error is not None else (
            f"non-finite {', '.join(bad)}" if bad else "non-finite parameters")
        log.warning("%s: %s; rolled back to the state before it (%d so far), training goes on", what, cause,
                    self.count)
