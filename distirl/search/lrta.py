"""Learning Real-Time A* (Korf 1990): search that learns its heuristic, a value function V(s), by acting.

From the current state s the agent looks one step ahead, sets ``h(s) <- max(h(s), min_a [c(s, a) + h(s')])``
(the Bellman backup of a deterministic shortest-path problem, kept monotone), and moves to the best successor.
Started with an admissible heuristic, h stays admissible, and repeated trials from the same start converge to
an optimal path: once a whole trial changes no h, its path cost is the optimal cost (Korf 1990, theorems 2-3).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from distirl.config import ConfigError
from distirl.search.heuristics import Heuristic
from distirl.search.strips import State, StripsProblem


@dataclass(frozen=True)
class LRTAConfig:
    """Trial and step budgets of LRTA*."""

    max_trials: int = 1_000
    """Trials from the initial state; LRTA* stops earlier once a trial changes no heuristic value."""
    max_steps: int = 10_000
    """Moves per trial before it is cut off."""

    def __post_init__(self) -> None:
        if self.max_trials < 1:
            raise ConfigError(f"lrta.max_trials must be >= 1, got {self.max_trials}")
        if self.max_steps < 1:
            raise ConfigError(f"lrta.max_steps must be >= 1, got {self.max_steps}")


@dataclass(frozen=True)
class LRTAResult:
    """LRTA*'s trials and what it learned."""

    trial_costs: tuple[float, ...]
    """Path cost of each trial (``inf`` for a trial cut off at ``max_steps``)."""
    converged: bool
    """Whether the last trial reached the goal without changing any heuristic value."""
    plan: tuple[int, ...]
    """Operator indices of the last trial's path."""
    h: dict[State, float]
    """The learned heuristic of every state it backed up."""
    backups: int
    """Backups that raised a value, over all trials."""

    @property
    def trials(self) -> int:
        """Trials run."""
        return len(self.trial_costs)


def lrta_star(problem: StripsProblem, h0: Heuristic, cfg: LRTAConfig = LRTAConfig()) -> LRTAResult:
    """Run LRTA* trials from ``problem.init`` until one changes no value or ``cfg.max_trials`` is reached.

    Ties between equally good successors go to the first operator, so a run is deterministic.
    """
    h: dict[State, float] = {}
    initial: dict[State, float] = {}   # h0 of every state looked at, computed once

    def value(s: State) -> float:
        v = h.get(s)
        if v is None:
            v = initial.get(s)
            if v is None:
                v = initial[s] = h0(problem, s)
        return v

    costs: list[float] = []
    backups = 0
    plan: list[int] = []
    converged = False
    for _ in range(cfg.max_trials):
        state, cost, changed, plan = problem.init, 0.0, False, []
        for _ in range(cfg.max_steps):
            if problem.is_goal(state):
                break
            best = (math.inf, -1, state, 0.0)
            for op, nxt, c in problem.successors(state):
                f = c + value(nxt)
                if f < best[0]:
                    best = (f, op, nxt, c)
            f, op, nxt, c = best
            if f > value(state):
                h[state] = f
                backups += 1
                changed = True
            if op < 0:
                break   # a dead end: no successor
            plan.append(op)
            cost += c
            state = nxt
        reached = problem.is_goal(state)
        costs.append(cost if reached else math.inf)
        if reached and not changed:
            converged = True
            break
    return LRTAResult(tuple(costs), converged, tuple(plan), dict(h), backups)
