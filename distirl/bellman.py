"""Value iteration: repeated Bellman optimality backups over a model's one-step lookahead.

Shared by tabular control (``distirl.tabular.dp``, Easy21's exact model) and inverse RL
(``distirl.irl.exact_mdp``, :class:`~distirl.envs.tabular_mdp.TabularMDP`). Each model supplies its
own lookahead ``q = R + gamma P v`` (dense for Easy21, whose rows lose the mass of ending episodes;
sparse for the IRL worlds); the backup, the stopping rule and the trace are written once here.
Reference: Sutton & Barto (2018), eq. 4.10 and section 4.4.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: one-step lookahead of a model: state values v (S,) -> action values q(s, a) = R(s, a) + gamma sum_s' P v, (S, A)
Lookahead = Callable[[np.ndarray], np.ndarray]

#: called after each backup with (iteration from 1, the new values v)
BackupCallback = Callable[[int, np.ndarray], None]


@dataclass(frozen=True)
class ValueIterationResult:
    """Outcome of :func:`value_iteration`."""

    v: np.ndarray
    """(S,) values after the last backup."""
    q: np.ndarray
    """(S, A) lookahead of ``v``."""
    iterations: int
    """Backups performed."""
    history: tuple[float, ...]
    """Per backup, the largest value change ``max_s |v_new(s) - v(s)|``."""
    converged: bool
    """True when the last change was below the tolerance, False when the iteration cap was reached."""


def bellman_optimality_backup(lookahead: Lookahead, v: np.ndarray) -> np.ndarray:
    """``(T v)(s) = max_a [R(s, a) + gamma sum_s' P(s' | s, a) v(s')]`` (S&B eq. 4.10), shape (S,)."""
    return lookahead(v).max(axis=1)


def value_iteration(lookahead: Lookahead, n_states: int, *, tol: float, max_iterations: int,
                    on_iteration: BackupCallback | None = None) -> ValueIterationResult:
    """Backups from ``v = 0`` until the largest change is below ``tol`` or ``max_iterations`` (S&B section 4.4)."""
    v = np.zeros(n_states)
    history: list[float] = []
    for it in range(1, max_iterations + 1):
        v_new = bellman_optimality_backup(lookahead, v)
        delta = float(np.abs(v_new - v).max())
        history.append(delta)
        v = v_new
        if on_iteration is not None:
            on_iteration(it, v)
        if delta < tol:
            return ValueIterationResult(v=v, q=lookahead(v), iterations=it, history=tuple(history), converged=True)
    return ValueIterationResult(v=v, q=lookahead(v), iterations=len(history), history=tuple(history),
                                converged=False)
