"""cvxpy solves whose outcome is a value: a status, the solution if any, and the constraints tried."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

OK_STATUSES = ("optimal", "optimal_inaccurate")


@dataclass(frozen=True)
class SolverResult:
    """Result of one LP/QP solve; never raised, always returned."""

    status: str
    """cvxpy status ('optimal', 'infeasible', 'unbounded', ...) or 'solver_error: <message>'."""
    value: float | None
    """Optimal objective value, None when not solved."""
    x: np.ndarray | None
    """Primary variable at the optimum (reward or weights), None when not solved."""
    constraints: tuple[str, ...]
    """Human-readable description of every constraint in the problem."""
    extra: dict | None = None
    """Other variables at the optimum (e.g. the margin t)."""

    @property
    def ok(self) -> bool:
        """True when the solver reports an (approximately) optimal solution."""
        return self.status in OK_STATUSES


def solve(problem: Any, primary: Any, constraints: Sequence[str], extra: dict | None = None) -> SolverResult:
    """Solve a cvxpy problem; exceptions become a 'solver_error' status."""
    import cvxpy as cp

    try:
        problem.solve()
    except (cp.SolverError, ValueError, ArithmeticError) as exc:
        return SolverResult(status=f"solver_error: {exc}", value=None, x=None, constraints=tuple(constraints))
    status = str(problem.status)
    if status not in OK_STATUSES or primary.value is None:
        return SolverResult(status=status, value=None, x=None, constraints=tuple(constraints))
    values = {k: (np.asarray(v.value).copy() if v.value is not None else None) for k, v in (extra or {}).items()}
    return SolverResult(status=status, value=float(problem.value), x=np.asarray(primary.value, dtype=np.float64).copy(),
                        constraints=tuple(constraints), extra=values)
