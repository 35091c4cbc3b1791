"""FF's search (Hoffmann & Nebel 2001): enforced hill-climbing with helpful actions, and a complete fallback.

Enforced hill-climbing (EHC) starts at the initial state; from the current state S it runs breadth-first search
until it generates a state S' with h(S') < h(S), strictly; S' becomes the current state and the path to it joins
the plan. Helpful actions prune that search: in a state S only the operators applicable in S that add an atom of
G_1(S), the goals FF's relaxed plan sets at layer 1, are tried. Both the pruning and the commitment lose
completeness: when a breadth-first search runs out of states (a dead end, or a plateau whose exits were pruned),
EHC has failed and FF runs complete greedy best-first search on h from the initial state instead.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from distirl.search.graph_search import SearchResult, greedy_best_first
from distirl.search.heuristics import Heuristic, h_ff, relaxed_plan_layers
from distirl.search.strips import State, StripsProblem


def helpful_actions(problem: StripsProblem, state: State) -> list[int]:
    """H(S): the operators applicable in ``state`` that add a goal FF's relaxed plan sets at layer 1 (none where
    the goal holds or is unreachable even relaxed)."""
    layers = relaxed_plan_layers(problem, state)
    if layers is None or len(layers[1]) < 2:
        return []
    g1 = layers[1][1]
    return [i for i in problem.applicable(state) if problem.operators[i].add & g1]


@dataclass(frozen=True)
class EHCResult:
    """EHC's outcome, with the fallback's work added in."""

    search: SearchResult
    """The plan found (EHC's, or the fallback's) and the expansions and generations of both."""
    fell_back: bool
    """Whether EHC failed and best-first search ran."""
    ehc_expanded: int
    """States EHC's breadth-first searches expanded."""
    evaluated: int
    """States whose heuristic EHC computed."""


class _Evaluator:
    """``evaluate(state) -> (h, operators to try)``, cached; one relaxed plan serves both for h_FF."""

    def __init__(self, problem: StripsProblem, h: Heuristic, helpful: bool) -> None:
        self.problem, self.h, self.helpful = problem, h, helpful
        self.cache: dict[State, tuple[float, list[int]]] = {}

    def __call__(self, state: State) -> tuple[float, list[int]]:
        if state in self.cache:
            return self.cache[state]
        problem = self.problem
        if self.h is h_ff:
            layers = relaxed_plan_layers(problem, state)
            value = math.inf if layers is None else sum(problem.operators[i].cost
                                                        for i in {i for layer in layers[0] for i in layer})
            g1 = layers[1][1] if layers is not None and len(layers[1]) > 1 else set()
            ops = [i for i in problem.applicable(state) if problem.operators[i].add & g1]
        else:
            value = self.h(problem, state)
            ops = helpful_actions(problem, state) if self.helpful else []
        if not self.helpful:
            ops = list(problem.applicable(state))
        self.cache[state] = (value, ops)
        return value, ops


def enforced_hill_climbing(problem: StripsProblem, h: Heuristic = h_ff, *, helpful: bool = True,
                           fallback: bool = True, max_expansions: int = 1_000_000) -> EHCResult:
    """FF's EHC on ``h`` (helpful-action pruning where ``helpful``), and greedy best-first search on ``h`` from the
    initial state where it fails and ``fallback`` is set; each of the two may expand ``max_expansions`` states."""
    evaluate = _Evaluator(problem, h, helpful)
    state, plan, expanded, generated = problem.init, [], 0, 0
    current = evaluate(state)[0]
    failed = current == math.inf
    while not failed and not problem.is_goal(state):
        parent: dict[State, tuple[State, int] | None] = {state: None}
        queue, better = deque([state]), None
        while queue and better is None and expanded < max_expansions:
            s = queue.popleft()
            expanded += 1
            for op in evaluate(s)[1]:
                nxt = (s - problem.operators[op].delete) | problem.operators[op].add
                generated += 1
                if nxt in parent:
                    continue
                parent[nxt] = (s, op)
                value = evaluate(nxt)[0]
                if value < current or problem.is_goal(nxt):
                    better = nxt
                    break
                if value < math.inf:
                    queue.append(nxt)
        if better is None:
            failed = True
            break
        path, s = [], better
        while (link := parent[s]) is not None:
            s, op = link
            path.append(op)
        plan += reversed(path)
        state, current = better, evaluate(better)[0]
    evaluated = len(evaluate.cache)
    if not failed:
        cost = sum(problem.operators[i].cost for i in plan)
        return EHCResult(SearchResult(tuple(plan), cost, expanded, generated), False, expanded, evaluated)
    if not fallback:
        return EHCResult(SearchResult(None, math.inf, expanded, generated), False, expanded, evaluated)
    found = greedy_best_first(problem, h, max_expansions=max_expansions)
    return EHCResult(SearchResult(found.plan, found.cost, expanded + found.expanded, generated + found.generated),
                     True, expanded, evaluated)
