"""GRAPHPLAN (Blum & Furst 1997): a planning graph with mutual exclusions, searched backwards for a parallel plan.

Layer i holds the atoms that may be true after i steps and the pairs of them that cannot be true together
(mutexes); between layers sit the operators applicable there, with a no-op per atom that carries it forward. Two
actions of a layer are mutex when one deletes what the other adds or needs (inconsistent effects, interference)
or when two of their preconditions are mutex (competing needs); two atoms are mutex when every way of making one
is mutex with every way of making the other. Once the goal atoms appear pairwise non-mutex, a backward search
picks non-mutex actions layer by layer; goal sets that failed at a layer are remembered (nogoods). The plan's
number of layers is the fewest parallel steps: with one hand in the blocks world no two real actions are
compatible, so it is also the fewest steps.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

from distirl.config import ConfigError
from distirl.search.strips import StripsProblem

Pair = frozenset[int]


@dataclass(frozen=True)
class _Action:
    op: int
    """Operator index, or -1 - atom for the no-op that carries ``atom``."""
    pre: frozenset[int]
    add: frozenset[int]
    delete: frozenset[int]


@dataclass(frozen=True)
class _Layer:
    facts: frozenset[int]
    fact_mutex: frozenset[Pair]
    actions: tuple[_Action, ...]
    """Actions applicable at this layer (no-ops first)."""
    action_mutex: frozenset[Pair]
    """Pairs of indices into ``actions``."""


@dataclass(frozen=True)
class GraphplanResult:
    """A parallel plan, or why there is none."""

    steps: tuple[tuple[int, ...], ...] | None
    """Operator indices of each parallel step (any order within a step is valid); None if unsolvable."""
    levels: int
    """Layers of the planning graph built."""
    nogoods: int
    """Goal sets recorded as failing at some layer."""

    @property
    def plan(self) -> tuple[int, ...] | None:
        """The steps one after another."""
        return None if self.steps is None else tuple(op for step in self.steps for op in step)

    @property
    def solved(self) -> bool:
        """Whether a plan was found."""
        return self.steps is not None


def _mutex_actions(actions: tuple[_Action, ...], fact_mutex: frozenset[Pair]) -> frozenset[Pair]:
    out = set()
    for i, j in combinations(range(len(actions)), 2):
        a, b = actions[i], actions[j]
        if (a.delete & (b.add | b.pre)) or (b.delete & (a.add | a.pre)) or any(
                frozenset((p, q)) in fact_mutex for p in a.pre for q in b.pre if p != q):
            out.add(frozenset((i, j)))
    return frozenset(out)


def _next_layer(problem: StripsProblem, facts: frozenset[int], fact_mutex: frozenset[Pair]) -> _Layer:
    """The actions of a layer and their mutexes."""
    noops = [_Action(-1 - p, frozenset((p,)), frozenset((p,)), frozenset()) for p in sorted(facts)]
    real = [_Action(i, op.pre, op.add, op.delete) for i, op in enumerate(problem.operators)
            if op.pre <= facts and not any(frozenset(pq) in fact_mutex for pq in combinations(op.pre, 2))]
    actions = tuple(noops + real)
    return _Layer(facts, fact_mutex, actions, _mutex_actions(actions, fact_mutex))


def _facts_after(layer: _Layer) -> tuple[frozenset[int], frozenset[Pair]]:
    """The atoms a layer's actions make true and which pairs of them are mutex."""
    achievers: dict[int, list[int]] = {}
    for i, a in enumerate(layer.actions):
        for p in a.add:
            achievers.setdefault(p, []).append(i)
    facts = frozenset(achievers)
    mutex = set()
    for p, q in combinations(sorted(facts), 2):
        if all(frozenset((i, j)) in layer.action_mutex if i != j else False
               for i in achievers[p] for j in achievers[q]):
            mutex.add(frozenset((p, q)))
    return facts, frozenset(mutex)


def _goals_possible(goals: frozenset[int], facts: frozenset[int], mutex: frozenset[Pair]) -> bool:
    return goals <= facts and not any(frozenset(pq) in mutex for pq in combinations(goals, 2))


class _Extractor:
    """Backward search for non-mutex actions over the layers, with nogoods."""

    def __init__(self, layers: list[_Layer]) -> None:
        self.layers = layers
        self.nogoods: set[tuple[int, frozenset[int]]] = set()

    def extract(self, goals: frozenset[int], level: int) -> list[tuple[int, ...]] | None:
        """Steps reaching ``goals`` at layer ``level`` from layer 0; None if impossible."""
        if level == 0:
            return [] if goals <= self.layers[0].facts else None
        if (level, goals) in self.nogoods:
            return None
        found = self._assign(sorted(goals), level - 1, [], set())
        if found is None:
            self.nogoods.add((level, goals))
        return found

    def _assign(self, goals: list[int], at: int, chosen: list[int], covered: set[int]) -> list[tuple[int, ...]] | None:
        layer = self.layers[at]
        open_goals = [g for g in goals if g not in covered]
        if not open_goals:
            pre = frozenset(p for i in chosen for p in layer.actions[i].pre)
            earlier = self.extract(pre, at)
            if earlier is None:
                return None
            return earlier + [tuple(sorted(layer.actions[i].op for i in chosen if layer.actions[i].op >= 0))]
        g = open_goals[0]
        for i, a in enumerate(layer.actions):
            if g not in a.add or any(frozenset((i, j)) in layer.action_mutex for j in chosen):
                continue
            found = self._assign(open_goals[1:], at, chosen + [i], covered | a.add)
            if found is not None:
                return found
        return None


def graphplan(problem: StripsProblem, *, max_levels: int = 100) -> GraphplanResult:
    """Expand the planning graph until a plan is extracted, the problem is shown unsolvable (the graph has levelled
    off and a further layer adds no nogood at the top), or ``max_levels`` layers are built."""
    if max_levels < 1:
        raise ConfigError(f"graphplan.max_levels must be >= 1, got {max_levels}")
    facts, mutex = frozenset(problem.init), frozenset()
    layers: list[_Layer] = []
    extractor = _Extractor(layers)
    level_off: int | None = None
    stalled: int | None = None
    for level in range(max_levels + 1):
        if _goals_possible(problem.goal, facts, mutex):
            if level == 0:
                return GraphplanResult((), 0, 0)
            steps = extractor.extract(problem.goal, level)
            if steps is not None:
                return GraphplanResult(tuple(s for s in steps if s), level, len(extractor.nogoods))
            if level_off is not None:
                count = sum(1 for lv, _ in extractor.nogoods if lv == level_off)
                if count == stalled:
                    return GraphplanResult(None, level, len(extractor.nogoods))
                stalled = count
        elif level_off is not None:
            return GraphplanResult(None, level, len(extractor.nogoods))
        layer = _next_layer(problem, facts, mutex)
        layers.append(layer)
        nxt_facts, nxt_mutex = _facts_after(layer)
        if level_off is None and (nxt_facts, nxt_mutex) == (facts, mutex):
            level_off = level
        facts, mutex = nxt_facts, nxt_mutex
    return GraphplanResult(None, max_levels, len(extractor.nogoods))
