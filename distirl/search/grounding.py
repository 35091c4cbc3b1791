"""Grounding strategies for the tabletop: ways to turn lifted actions into executable, parameterised ones.

- ``grid(K)``, pre-determined action parameterisations: ``put-down(a)`` only at the K slot centres
  ``L (k + 1/2) / K`` and ``stack(a,b)`` only exactly centred on b; breadth-first search over the world states
  these reach (complete and shortest for that grid, blind to every position off it).
- ``sampled_bfs(N)``, breadth-first search with sampled action parameterisations: each expansion draws N centres
  per lifted put-down and stack, and every valid one is a child; two world states are one node when they map to
  the same predicates and every block's centre falls in the same cell of width ``resolution``.
- ``lazy(M)``, lazy grounding: plan in predicate space (breadth-first, so shortest), then ground the steps in
  order, drawing up to M centres for each; a step that finds none is forbidden in that symbolic state and the
  rest is replanned from the current world state (the bans lift once a block is set down somewhere).
- ``greedy(M)``, greedy grounding: breadth-first search in predicate space whose nodes carry a world state; a new
  symbolic successor draws up to M centres and commits the first valid one into its node (an edge with none
  stays open for another path).

A motion-feasibility check is one call of :func:`~distirl.search.tabletop.placement_ok` (picks need none).
"""
from __future__ import annotations

import re
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from distirl.config import ConfigError
from distirl.search.strips import State, StripsProblem
from distirl.search.tabletop import (
    Step,
    TabletopProblem,
    WorldState,
    apply_action,
    lifted_actions,
    parameter_range,
    placement_ok,
    symbolic_state,
    takes_parameter,
)

_STRATEGY = re.compile(r"^(grid|sampled_bfs|lazy|greedy)\((\d+)\)$")


def check_strategy(spec: str, key: str) -> None:
    """Raise a ConfigError naming ``key`` unless ``spec`` is ``grid(K)``, ``sampled_bfs(N)``, ``lazy(M)`` or
    ``greedy(M)`` with a count >= 1."""
    m = _STRATEGY.match(spec)
    if m is None or int(m.group(2)) < 1:
        raise ConfigError(f"{key}: unknown grounding strategy {spec!r}; strategies: grid(K) (K table slots), "
                          "sampled_bfs(N) (N samples per lifted action and expansion), lazy(M), greedy(M) (M samples "
                          "per step), each count >= 1")


@dataclass(frozen=True)
class GroundingResult:
    """What one strategy found on one problem and what it cost."""

    plan: tuple[Step, ...] | None
    """Grounded actions from the initial world state to a goal; None if none was found."""
    checks: int
    """Motion-feasibility checks made."""
    expanded: int
    """Search nodes expanded (lazy grounding: symbolic states, over every replan)."""
    replans: int = 0
    """Lazy grounding: symbolic replans after a step found no valid parameter."""

    @property
    def solved(self) -> bool:
        """Whether a plan was found."""
        return self.plan is not None


class _Checks:
    """Counts motion-feasibility checks."""

    def __init__(self, problem: TabletopProblem) -> None:
        self.world, self.count = problem.world, 0

    def __call__(self, state: WorldState, a: int, b: int | None, x: float) -> bool:
        self.count += 1
        return placement_ok(self.world, state, a, b, x)


def sample_until_valid(check: Callable[[WorldState, int, int | None, float], bool], world_state: WorldState,
                       lo_hi: tuple[float, float], a: int, b: int | None, rng: np.random.Generator,
                       budget: int) -> float | None:
    """Draw centres uniformly from ``lo_hi`` until one passes ``check``; None after ``budget`` draws."""
    for _ in range(budget):
        x = float(rng.uniform(*lo_hi))
        if check(world_state, a, b, x):
            return x
    return None


def grid_slots(length: float, k: int) -> list[float]:
    """The K pre-determined table positions ``L (k + 1/2) / K``."""
    return [length * (i + 0.5) / k for i in range(k)]


def _key(sym: State, state: WorldState, resolution: float) -> tuple:
    return sym, tuple(None if z < 0 else round(x / resolution) for x, z in zip(state.x, state.z))


def _plan(parent: dict, key: tuple) -> tuple[Step, ...]:
    steps = []
    while (link := parent[key]) is not None:
        key, step = link
        steps.append(step)
    return tuple(reversed(steps))


def _world_bfs(problem: TabletopProblem, proposals: Callable[[WorldState, int, int | None], Iterable[float]],
               resolution: float, max_expansions: int) -> GroundingResult:
    """Breadth-first search over world states; a put-down or stack tries each centre ``proposals`` gives."""
    sym_problem, actions, check = problem.symbolic, lifted_actions(problem.symbolic), _Checks(problem)
    start_sym = sym_problem.init
    start = _key(start_sym, problem.init, resolution)
    parent: dict[tuple, tuple | None] = {start: None}
    if sym_problem.is_goal(start_sym):
        return GroundingResult((), 0, 0)
    queue, expanded = deque([(start, start_sym, problem.init)]), 0
    while queue and expanded < max_expansions:
        key, sym, state = queue.popleft()
        expanded += 1
        for op in sym_problem.applicable(sym):
            kind, a, b = actions[op]
            operator = sym_problem.operators[op]
            nxt_sym = (sym - operator.delete) | operator.add
            xs = [x for x in proposals(state, a, b) if check(state, a, b, x)] if takes_parameter(kind) else [None]
            for x in xs:
                nxt = apply_action(state, kind, a, b, x)
                nkey = _key(nxt_sym, nxt, resolution)
                if nkey in parent:
                    continue
                parent[nkey] = (key, (op, x))
                if sym_problem.is_goal(nxt_sym):
                    return GroundingResult(_plan(parent, nkey), check.count, expanded)
                queue.append((nkey, nxt_sym, nxt))
    return GroundingResult(None, check.count, expanded)


def grid_search(problem: TabletopProblem, k: int, *, max_expansions: int) -> GroundingResult:
    """Pre-determined parameterisations: put-downs at the K grid slots, stacks exactly centred."""
    slots = grid_slots(problem.world.length, k)

    def proposals(state: WorldState, a: int, b: int | None) -> list[float]:
        return slots if b is None else [state.x[b]]

    return _world_bfs(problem, proposals, 1e-9, max_expansions)


def sampled_bfs(problem: TabletopProblem, n: int, rng: np.random.Generator, *, resolution: float,
                max_expansions: int) -> GroundingResult:
    """Breadth-first search drawing ``n`` centres per lifted put-down and stack at every expansion."""
    world = problem.world

    def proposals(state: WorldState, a: int, b: int | None) -> list[float]:
        return rng.uniform(*parameter_range(world, state, a, b), size=n).tolist()

    return _world_bfs(problem, proposals, resolution, max_expansions)


def greedy_grounding(problem: TabletopProblem, m: int, rng: np.random.Generator, *,
                     max_expansions: int) -> GroundingResult:
    """Breadth-first search in predicate space committing the first valid sampled parameterisation of each new
    successor (up to ``m`` draws) into its node."""
    sym_problem, actions, check = problem.symbolic, lifted_actions(problem.symbolic), _Checks(problem)
    parent: dict[State, tuple[State, Step] | None] = {sym_problem.init: None}
    if sym_problem.is_goal(sym_problem.init):
        return GroundingResult((), 0, 0)
    queue, expanded = deque([(sym_problem.init, problem.init)]), 0
    while queue and expanded < max_expansions:
        sym, state = queue.popleft()
        expanded += 1
        for op in sym_problem.applicable(sym):
            operator = sym_problem.operators[op]
            nxt_sym = (sym - operator.delete) | operator.add
            if nxt_sym in parent:
                continue
            kind, a, b = actions[op]
            x = None
            if takes_parameter(kind):
                x = sample_until_valid(check, state, parameter_range(problem.world, state, a, b), a, b, rng, m)
                if x is None:
                    continue
            parent[nxt_sym] = (sym, (op, x))
            if sym_problem.is_goal(nxt_sym):
                return GroundingResult(_plan(parent, nxt_sym), check.count, expanded)
            queue.append((nxt_sym, apply_action(state, kind, a, b, x)))
    return GroundingResult(None, check.count, expanded)


def symbolic_bfs(problem: StripsProblem, start: State, forbidden: set[tuple[State, int]],
                 max_expansions: int) -> tuple[list[int] | None, int]:
    """Shortest operator sequence from ``start`` to a goal that takes no ``(state, operator)`` pair of
    ``forbidden``, and the states expanded; None for the plan when there is none."""
    parent: dict[State, tuple[State, int] | None] = {start: None}
    if problem.is_goal(start):
        return [], 0
    queue, expanded = deque([start]), 0
    while queue and expanded < max_expansions:
        state = queue.popleft()
        expanded += 1
        for op, nxt, _ in problem.successors(state):
            if nxt in parent or (state, op) in forbidden:
                continue
            parent[nxt] = (state, op)
            if problem.is_goal(nxt):
                ops = []
                while (link := parent[nxt]) is not None:
                    nxt, o = link
                    ops.append(o)
                return ops[::-1], expanded
            queue.append(nxt)
    return None, expanded


def lazy_grounding(problem: TabletopProblem, m: int, rng: np.random.Generator, *, max_replans: int,
                   max_expansions: int) -> GroundingResult:
    """Plan symbolically, then ground step by step with up to ``m`` draws each; forbid a step that finds no valid
    parameter and replan from there, at most ``max_replans`` times; a put-down or stack that succeeds lifts the
    bans."""
    sym_problem, actions, check = problem.symbolic, lifted_actions(problem.symbolic), _Checks(problem)
    state, plan, forbidden, expanded = problem.init, [], set(), 0
    for replans in range(max_replans + 1):
        sym = symbolic_state(sym_problem, problem.world, state)
        ops, used = symbolic_bfs(sym_problem, sym, forbidden, max_expansions)
        expanded += used
        if ops is None:
            break
        for op in ops:
            kind, a, b = actions[op]
            x = None
            if takes_parameter(kind):
                x = sample_until_valid(check, state, parameter_range(problem.world, state, a, b), a, b, rng, m)
                if x is None:
                    forbidden.add((sym, op))
                    break
            operator = sym_problem.operators[op]
            state, sym = apply_action(state, kind, a, b, x), (sym - operator.delete) | operator.add
            plan.append((op, x))
            if takes_parameter(kind):
                forbidden.clear()                  # a block moved: what failed before may fit now
        else:
            return GroundingResult(tuple(plan), check.count, expanded, replans)
    return GroundingResult(None, check.count, expanded, replans)


def run_strategy(spec: str, problem: TabletopProblem, rng: np.random.Generator, *, max_expansions: int,
                 max_replans: int, resolution: float) -> GroundingResult:
    """Solve ``problem`` with the strategy ``spec`` (checked by :func:`check_strategy`)."""
    kind, count = _STRATEGY.match(spec).groups()
    n = int(count)
    if kind == "grid":
        return grid_search(problem, n, max_expansions=max_expansions)
    if kind == "sampled_bfs":
        return sampled_bfs(problem, n, rng, resolution=resolution, max_expansions=max_expansions)
    if kind == "greedy":
        return greedy_grounding(problem, n, rng, max_expansions=max_expansions)
    return lazy_grounding(problem, n, rng, max_replans=max_replans, max_expansions=max_expansions)
