"""Heuristics from the delete relaxation: h_max, h_add and FF's relaxed plan.

Ignoring every operator's delete list gives a problem in which atoms only accumulate. Its reachability
layers form GRAPHPLAN's relaxed planning graph: layer 0 is the state, layer i + 1 adds everything an
operator applicable in layer i adds. With unit costs, h_max is the first layer holding the whole goal,
which never exceeds the true cost (admissible); h_add sums the atoms' costs instead (more informed, not
admissible); h_FF counts the distinct operators of a relaxed plan extracted backwards through the layers
(Hoffmann & Nebel 2001).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from distirl.search.strips import State, StripsProblem

Heuristic = Callable[[StripsProblem, State], float]
"""``h(problem, state)``: an estimate of the cost from ``state`` to a goal; ``math.inf`` where none is reachable."""


def relaxed_atom_costs(problem: StripsProblem, state: State, combine: Callable[[list[float]], float]) -> list[float]:
    """Each atom's cost in the delete relaxation, from ``state``: 0 for the atoms of ``state``, else the least
    ``cost(op) + combine(costs of op's preconditions)`` over its achievers (Bonet & Geffner's fixpoint)."""
    cost = [math.inf] * len(problem.atoms)
    for a in state:
        cost[a] = 0.0
    changed = True
    while changed:
        changed = False
        for op in problem.operators:
            pre = [cost[a] for a in op.pre]
            if any(c == math.inf for c in pre):
                continue
            value = op.cost + (combine(pre) if pre else 0.0)
            for a in op.add:
                if value < cost[a]:
                    cost[a] = value
                    changed = True
    return cost


def h_max(problem: StripsProblem, state: State) -> float:
    """The costliest goal atom when each atom costs its costliest precondition plus the achiever (admissible)."""
    cost = relaxed_atom_costs(problem, state, max)
    return max((cost[g] for g in problem.goal), default=0.0)


def h_add(problem: StripsProblem, state: State) -> float:
    """The sum of the goal atoms' costs when each atom costs the sum of its preconditions plus the achiever."""
    cost = relaxed_atom_costs(problem, state, sum)
    return sum(cost[g] for g in problem.goal)


def goal_count(problem: StripsProblem, state: State) -> float:
    """How many goal atoms do not hold (not admissible: one operator may achieve several)."""
    return float(len(problem.goal - state))


def blind(problem: StripsProblem, state: State) -> float:
    """0 in a goal state, else the cheapest operator cost (admissible, uninformed)."""
    if problem.is_goal(state):
        return 0.0
    return min(op.cost for op in problem.operators)


@dataclass(frozen=True)
class RelaxedPlanningGraph:
    """GRAPHPLAN's layers with delete lists ignored."""

    fact_level: dict[int, int]
    """Atom -> first layer in which it holds (atoms never reached are absent)."""
    op_level: dict[int, int]
    """Operator index -> first layer in which it applies."""
    depth: int
    """Layers built: the first that holds the goal, or the fixpoint where nothing new is added."""

    def goal_level(self, goal: frozenset[int]) -> int | None:
        """The first layer holding every atom of ``goal``; None if the fixpoint does not hold it."""
        if any(g not in self.fact_level for g in goal):
            return None
        return max((self.fact_level[g] for g in goal), default=0)


def relaxed_planning_graph(problem: StripsProblem, state: State) -> RelaxedPlanningGraph:
    """Build layers from ``state`` until the goal holds or no operator adds anything new."""
    fact_level = {a: 0 for a in state}
    op_level: dict[int, int] = {}
    depth = 0
    while not all(g in fact_level for g in problem.goal):
        new = []
        for i, op in enumerate(problem.operators):
            if i not in op_level and all(a in fact_level for a in op.pre):
                op_level[i] = depth
                new += [a for a in op.add if a not in fact_level]
        if not new:
            break
        depth += 1
        for a in new:
            fact_level.setdefault(a, depth)
    return RelaxedPlanningGraph(fact_level, op_level, depth)


def relaxed_plan_layers(problem: StripsProblem, state: State) -> tuple[list[list[int]], list[set[int]]] | None:
    """FF's relaxed plan from ``state`` by layer: the operators chosen at each layer 0..top-1 and the goals set at
    each layer 0..top (goal atoms and the preconditions of chosen operators, at their first level); None if the
    goal is unreachable even relaxed.

    Backwards from the top layer, each open goal at layer i takes the achiever first applicable at layer i - 1
    whose preconditions are easiest (least sum of levels), and those preconditions become goals at their levels; a
    goal that an operator already chosen at the same layer adds needs no achiever of its own. (FF also marks those
    atoms true one layer down; that can put an operator before the one adding its precondition, so it is not done.)
    """
    graph = relaxed_planning_graph(problem, state)
    top = graph.goal_level(problem.goal)
    if top is None:
        return None
    goals: list[set[int]] = [set() for _ in range(top + 1)]
    for g in problem.goal:
        goals[graph.fact_level[g]].add(g)
    achieved_at: list[set[int]] = [set() for _ in range(top + 1)]
    chosen: list[list[int]] = [[] for _ in range(top)]
    for level in range(top, 0, -1):
        for g in sorted(goals[level]):
            if g in achieved_at[level]:
                continue
            candidates = [i for i, lv in graph.op_level.items() if lv == level - 1 and g in problem.operators[i].add]
            best = min(candidates, key=lambda i: (sum(graph.fact_level[a] for a in problem.operators[i].pre), i))
            op = problem.operators[best]
            chosen[level - 1].append(best)
            achieved_at[level] |= op.add
            for a in op.pre:
                if graph.fact_level[a] > 0:
                    goals[graph.fact_level[a]].add(a)
    return chosen, goals


def relaxed_plan(problem: StripsProblem, state: State) -> list[int] | None:
    """FF's relaxed plan from ``state``: operator indices in layer order (each applicable, deletes ignored, once
    the earlier ones have added their atoms); None if the goal is unreachable even relaxed
    (:func:`relaxed_plan_layers`)."""
    layers = relaxed_plan_layers(problem, state)
    return None if layers is None else [i for layer in layers[0] for i in layer]


def h_ff(problem: StripsProblem, state: State) -> float:
    """The cost of FF's relaxed plan (with unit costs, its number of distinct operators); ``inf`` if none."""
    plan = relaxed_plan(problem, state)
    if plan is None:
        return math.inf
    return sum(problem.operators[i].cost for i in set(plan))


HEURISTICS: dict[str, Heuristic] = {
    "blind": blind,
    "goal_count": goal_count,
    "h_max": h_max,
    "h_add": h_add,
    "h_ff": h_ff,
}
"""Heuristics by name, as a config names them."""
