"""State-space search over a STRIPS problem: breadth-first, A*, greedy best-first and iterated width.

Every search is a graph search (a state is expanded at most once) bounded by ``max_expansions``.
Iterated width (Lipovetzky & Geffner 2012) is breadth-first search that prunes each generated state whose
novelty exceeds k: the novelty of a state is the size of the smallest set of its atoms that no state generated
before it made true together. IW(k) is complete and optimal for problems of width at most k; iterative
width runs IW(1), IW(2), ... until one solves the problem; serialised IW (SIW) runs it towards one more goal atom
at a time.
"""
from __future__ import annotations

import heapq
import itertools
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from distirl.config import ConfigError
from distirl.search.heuristics import Heuristic
from distirl.search.strips import State, StripsProblem


@dataclass(frozen=True)
class SearchResult:
    """What one search found and what it cost."""

    plan: tuple[int, ...] | None
    """Operator indices from the initial state to a goal state; None if none was found."""
    cost: float
    """The plan's cost (``inf`` without a plan)."""
    expanded: int
    """States whose successors were generated."""
    generated: int
    """Successor states generated (duplicates included)."""
    width: int | None = None
    """The k of the IW(k) that found the plan (iterated width only)."""

    @property
    def solved(self) -> bool:
        """Whether a plan was found."""
        return self.plan is not None


def _check_budget(max_expansions: int) -> None:
    if max_expansions < 1:
        raise ConfigError(f"max_expansions must be >= 1, got {max_expansions}")


def _plan(parent: dict[State, tuple[State, int] | None], state: State) -> tuple[int, ...]:
    ops = []
    while (link := parent[state]) is not None:
        state, op = link
        ops.append(op)
    return tuple(reversed(ops))


def _result(problem: StripsProblem, plan: tuple[int, ...] | None, expanded: int, generated: int,
            width: int | None = None) -> SearchResult:
    cost = math.inf if plan is None else sum(problem.operators[i].cost for i in plan)
    return SearchResult(plan, cost, expanded, generated, width)


def _breadth_first(problem: StripsProblem, start: State, done: Callable[[State], bool],
                   keep: Callable[[State], bool], max_expansions: int, width: int | None = None) -> SearchResult:
    """Breadth-first graph search from ``start`` with the goal test ``done`` at generation; a new non-goal state is
    queued only where ``keep`` says so (IW's novelty pruning; always, for plain breadth-first search)."""
    _check_budget(max_expansions)
    parent: dict[State, tuple[State, int] | None] = {start: None}
    if done(start):
        return _result(problem, (), 0, 0, width)
    queue, expanded, generated = deque([start]), 0, 0
    while queue and expanded < max_expansions:
        state = queue.popleft()
        expanded += 1
        for op, nxt, _ in problem.successors(state):
            generated += 1
            if nxt in parent:
                continue
            if done(nxt):
                parent[nxt] = (state, op)
                return _result(problem, _plan(parent, nxt), expanded, generated, width)
            if keep(nxt):
                parent[nxt] = (state, op)
                queue.append(nxt)
    return _result(problem, None, expanded, generated, width)


def breadth_first(problem: StripsProblem, *, max_expansions: int = 1_000_000) -> SearchResult:
    """Breadth-first graph search with the goal test at generation: the fewest operators (optimal for unit
    costs)."""
    return _breadth_first(problem, problem.init, problem.is_goal, lambda s: True, max_expansions)


def best_first(problem: StripsProblem, h: Heuristic, *, weight_g: float, weight_h: float,
               max_expansions: int = 1_000_000) -> SearchResult:
    """Best-first graph search on ``f = weight_g * g + weight_h * h`` (ties to the lower h, then first in); a
    cheaper path to a queued state reopens it. States with ``h = inf`` are dropped."""
    _check_budget(max_expansions)
    start = problem.init
    tie = itertools.count()
    h0 = h(problem, start)
    g_of: dict[State, float] = {start: 0.0}
    parent: dict[State, tuple[State, int] | None] = {start: None}
    heap = [(weight_h * h0, h0, next(tie), start)] if h0 < math.inf else []
    closed: set[State] = set()
    expanded = generated = 0
    cache: dict[State, float] = {start: h0}
    while heap and expanded < max_expansions:
        _, _, _, state = heapq.heappop(heap)
        if state in closed:
            continue
        if problem.is_goal(state):
            return _result(problem, _plan(parent, state), expanded, generated)
        closed.add(state)
        expanded += 1
        for op, nxt, cost in problem.successors(state):
            generated += 1
            g = g_of[state] + cost
            if nxt in g_of and g_of[nxt] <= g:
                continue
            hn = cache.get(nxt)
            if hn is None:
                hn = cache[nxt] = h(problem, nxt)
            if hn == math.inf:
                continue
            g_of[nxt], parent[nxt] = g, (state, op)
            closed.discard(nxt)
            heapq.heappush(heap, (weight_g * g + weight_h * hn, hn, next(tie), nxt))
    return _result(problem, None, expanded, generated)


def astar(problem: StripsProblem, h: Heuristic, *, max_expansions: int = 1_000_000) -> SearchResult:
    """A*: optimal with an admissible ``h`` (Hart, Nilsson & Raphael 1968)."""
    return best_first(problem, h, weight_g=1.0, weight_h=1.0, max_expansions=max_expansions)


def greedy_best_first(problem: StripsProblem, h: Heuristic, *, max_expansions: int = 1_000_000) -> SearchResult:
    """Greedy best-first search on h alone: fast, not optimal."""
    return best_first(problem, h, weight_g=0.0, weight_h=1.0, max_expansions=max_expansions)


class NoveltyTable:
    """The atom sets of size 1..k seen so far in a search."""

    def __init__(self, k: int) -> None:
        if k < 1:
            raise ConfigError(f"width k must be >= 1, got {k}")
        self.k = k
        self.seen: set[tuple[int, ...]] = set()

    def novelty(self, state: State) -> int:
        """The size of the smallest atom set of ``state`` not seen before (``k + 1`` if every set up to size k
        was)."""
        atoms = sorted(state)
        for size in range(1, self.k + 1):
            if any(t not in self.seen for t in itertools.combinations(atoms, size)):
                return size
        return self.k + 1

    def add(self, state: State) -> None:
        """Record every atom set of size 1..k of ``state`` as seen."""
        atoms = sorted(state)
        for size in range(1, self.k + 1):
            self.seen.update(itertools.combinations(atoms, size))


def iw(problem: StripsProblem, k: int, *, max_expansions: int = 1_000_000, start: State | None = None,
       reached: Callable[[State], bool] | None = None) -> SearchResult:
    """IW(k): breadth-first search that prunes every generated state of novelty above ``k``; from ``start`` (the
    initial state if None) to a state where ``reached`` holds (a goal state if None)."""
    table = NoveltyTable(k)
    start = problem.init if start is None else start
    table.add(start)

    def novel(state: State) -> bool:
        if table.novelty(state) > k:
            return False
        table.add(state)
        return True

    return _breadth_first(problem, start, problem.is_goal if reached is None else reached, novel, max_expansions,
                          width=k)


def iterative_width(problem: StripsProblem, max_width: int, *, max_expansions: int = 1_000_000) -> SearchResult:
    """IW(1), IW(2), ... up to IW(``max_width``) until one solves the problem; the counts add up over the tries."""
    if max_width < 1:
        raise ConfigError(f"max_width must be >= 1, got {max_width}")
    expanded = generated = 0
    for k in range(1, max_width + 1):
        found = iw(problem, k, max_expansions=max_expansions)
        expanded, generated = expanded + found.expanded, generated + found.generated
        if found.solved:
            return _result(problem, found.plan, expanded, generated, k)
    return _result(problem, None, expanded, generated, None)


def serialized_iw(problem: StripsProblem, max_width: int, *, max_expansions: int = 1_000_000) -> SearchResult:
    """SIW (Lipovetzky & Geffner 2012): from the current state, IW(1), IW(2), ... up to IW(``max_width``) to the
    nearest state with more goal atoms true, then again from there; the plan joins those steps (not optimal).
    ``width`` is the largest k a step needed."""
    if max_width < 1:
        raise ConfigError(f"max_width must be >= 1, got {max_width}")
    state, plan, expanded, generated, widest = problem.init, [], 0, 0, 0
    while not problem.is_goal(state):
        held = len(problem.goal & state)

        def more_goals(s: State, held: int = held) -> bool:
            return len(problem.goal & s) > held

        for k in range(1, max_width + 1):
            found = iw(problem, k, max_expansions=max_expansions, start=state, reached=more_goals)
            expanded, generated = expanded + found.expanded, generated + found.generated
            if found.solved:
                break
        else:
            return _result(problem, None, expanded, generated, None)
        for op in found.plan:
            state = (state - problem.operators[op].delete) | problem.operators[op].add
        plan += found.plan
        widest = max(widest, k)
    return _result(problem, tuple(plan), expanded, generated, widest)


def goal_distances(problem: StripsProblem, *, max_states: int = 200_000) -> dict[State, int]:
    """The exact number of operators from every reachable state to the nearest goal state (h* with unit costs),
    by one breadth-first search backwards over the reachable graph; unreachable-goal states are absent."""
    states: list[State] = [problem.init]
    index = {problem.init: 0}
    preds: list[list[int]] = [[]]
    i = 0
    while i < len(states):
        for _, nxt, _ in problem.successors(states[i]):
            j = index.get(nxt)
            if j is None:
                if len(states) >= max_states:
                    raise ConfigError(f"goal_distances: more than {max_states} reachable states")
                j = index[nxt] = len(states)
                states.append(nxt)
                preds.append([])
            preds[j].append(i)
        i += 1
    dist = {j: 0 for j, s in enumerate(states) if problem.is_goal(s)}
    queue = deque(dist)
    while queue:
        j = queue.popleft()
        for p in preds[j]:
            if p not in dist:
                dist[p] = dist[j] + 1
                queue.append(p)
    return {states[j]: d for j, d in dist.items()}
