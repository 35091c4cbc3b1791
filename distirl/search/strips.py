"""Grounded STRIPS planning problems and the blocks world.

A state is the frozenset of the atom indices true in it. An operator applies where its preconditions
hold and leads to ``(state - delete) | add``. This is the "grounded" representation of the planning
recap: every parameterisation of an action schema is its own operator.
"""
from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from distirl.config import ConfigError

State = frozenset[int]
"""The atoms (indices into ``StripsProblem.atoms``) true in a state."""


@dataclass(frozen=True)
class Operator:
    """One grounded action."""

    name: str
    """Printable name, e.g. ``stack(a,b)``."""
    pre: frozenset[int]
    """Atoms that must hold for the operator to apply."""
    add: frozenset[int]
    """Atoms made true."""
    delete: frozenset[int]
    """Atoms made false (an atom both added and deleted ends true)."""
    cost: float = 1.0
    """Action cost, > 0."""

    def __post_init__(self) -> None:
        if not self.cost > 0:
            raise ConfigError(f"operator {self.name}: cost must be > 0, got {self.cost}")
        if not self.add and not self.delete:
            raise ConfigError(f"operator {self.name}: it adds and deletes nothing")


@dataclass(frozen=True)
class StripsProblem:
    """Atoms, operators, an initial state and a (conjunctive) goal."""

    atoms: tuple[str, ...]
    """Atom names; an atom is referred to by its index here."""
    operators: tuple[Operator, ...]
    """Grounded operators."""
    init: State
    """Initial state."""
    goal: frozenset[int]
    """Atoms that must all hold in a goal state."""

    def __post_init__(self) -> None:
        n = len(self.atoms)
        if len(set(self.atoms)) != n:
            raise ConfigError("StripsProblem.atoms: names must be distinct")
        for where, atoms in (("init", self.init), ("goal", self.goal)):
            if any(not 0 <= a < n for a in atoms):
                raise ConfigError(f"StripsProblem.{where}: atom index outside [0, {n})")
        for op in self.operators:
            if any(not 0 <= a < n for a in op.pre | op.add | op.delete):
                raise ConfigError(f"operator {op.name}: atom index outside [0, {n})")

    def is_goal(self, state: State) -> bool:
        """Whether every goal atom holds in ``state``."""
        return self.goal <= state

    def applicable(self, state: State) -> Iterator[int]:
        """Indices of the operators whose preconditions hold in ``state``."""
        return (i for i, op in enumerate(self.operators) if op.pre <= state)

    def successors(self, state: State) -> Iterator[tuple[int, State, float]]:
        """``(operator index, next state, cost)`` for every applicable operator."""
        for i in self.applicable(state):
            op = self.operators[i]
            yield i, (state - op.delete) | op.add, op.cost

    def atom_names(self, state: State) -> list[str]:
        """The names of the atoms true in ``state``, sorted."""
        return sorted(self.atoms[a] for a in state)

    def with_goal(self, goal: frozenset[int]) -> StripsProblem:
        """The same problem with another goal."""
        return StripsProblem(self.atoms, self.operators, self.init, frozenset(goal))


def run_plan(problem: StripsProblem, plan: Sequence[int]) -> tuple[State, float]:
    """Apply ``plan`` (operator indices) from the initial state: ``(final state, cost)``; a ValueError names the
    first step whose preconditions fail."""
    state, cost = problem.init, 0.0
    for step, i in enumerate(plan):
        op = problem.operators[i]
        if not op.pre <= state:
            missing = [problem.atoms[a] for a in sorted(op.pre - state)]
            raise ValueError(f"plan step {step} ({op.name}) is not applicable: {missing} do not hold")
        state = (state - op.delete) | op.add
        cost += op.cost
    return state, cost


def is_valid_plan(problem: StripsProblem, plan: Sequence[int]) -> bool:
    """Whether ``plan`` applies step by step from the initial state and ends in a goal state."""
    try:
        state, _ = run_plan(problem, plan)
    except ValueError:
        return False
    return problem.is_goal(state)


Towers = tuple[tuple[int, ...], ...]
"""A blocks-world configuration: each tower listed bottom to top, blocks numbered 0..n-1."""


def _check_towers(towers: Towers, n: int, key: str) -> None:
    blocks = sorted(b for t in towers for b in t)
    if blocks != list(range(n)) or any(not t for t in towers):
        raise ConfigError(f"{key}: towers must hold each of the blocks 0..{n - 1} exactly once, got {towers}")


def blocks_world(n: int, init: Towers, goal: Towers) -> StripsProblem:
    """The four-operator blocks world (pick-up, put-down, stack, unstack) with one hand.

    The goal is the whole ``goal`` configuration: every ``on`` atom of its towers and ``ontable`` for its bottoms.
    """
    if n < 1:
        raise ConfigError(f"blocks: need at least 1 block, got {n}")
    _check_towers(init, n, "init")
    _check_towers(goal, n, "goal")
    names = [chr(ord("a") + i) if n <= 26 else f"b{i}" for i in range(n)]
    atoms: list[str] = ["handempty"]
    atoms += [f"ontable({x})" for x in names] + [f"clear({x})" for x in names] + [f"holding({x})" for x in names]
    atoms += [f"on({names[x]},{names[y]})" for x in range(n) for y in range(n) if x != y]
    index = {a: i for i, a in enumerate(atoms)}

    def at(*keys: str) -> frozenset[int]:
        return frozenset(index[k] for k in keys)

    ops = []
    for x in names:
        ops.append(Operator(f"pick-up({x})", at(f"clear({x})", f"ontable({x})", "handempty"), at(f"holding({x})"),
                            at(f"clear({x})", f"ontable({x})", "handempty")))
        ops.append(Operator(f"put-down({x})", at(f"holding({x})"), at(f"clear({x})", f"ontable({x})", "handempty"),
                            at(f"holding({x})")))
    for x in names:
        for y in names:
            if x == y:
                continue
            ops.append(Operator(f"stack({x},{y})", at(f"holding({x})", f"clear({y})"),
                                at(f"on({x},{y})", f"clear({x})", "handempty"), at(f"holding({x})", f"clear({y})")))
            ops.append(Operator(f"unstack({x},{y})", at(f"on({x},{y})", f"clear({x})", "handempty"),
                                at(f"holding({x})", f"clear({y})"), at(f"on({x},{y})", f"clear({x})", "handempty")))

    def configuration(towers: Towers, *, full: bool) -> frozenset[int]:
        keys = ["handempty"] if full else []
        for t in towers:
            keys.append(f"ontable({names[t[0]]})")
            keys += [f"on({names[t[i + 1]]},{names[t[i]]})" for i in range(len(t) - 1)]
            if full:
                keys.append(f"clear({names[t[-1]]})")
        return at(*keys)

    return StripsProblem(tuple(atoms), tuple(ops), configuration(init, full=True), configuration(goal, full=False))


def random_towers(n: int, rng: np.random.Generator) -> Towers:
    """A random configuration of ``n`` blocks: a random order cut into towers at random places (each of the n - 1
    gaps is a cut with probability 1/2). Not uniform over configurations; every configuration has positive
    probability."""
    order = [int(b) for b in rng.permutation(n)]
    cuts = [i + 1 for i in range(n - 1) if rng.random() < 0.5]
    bounds = [0, *cuts, n]
    return tuple(tuple(order[a:b]) for a, b in zip(bounds[:-1], bounds[1:], strict=True))


def random_blocks_problems(n: int, count: int, seed: int) -> list[StripsProblem]:
    """``count`` blocks-world problems with random initial and goal configurations (never equal; ``n >= 2``)."""
    if n < 2:
        raise ConfigError(f"blocks: random problems need at least 2 blocks (one block has one configuration), got {n}")
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        init, goal = random_towers(n, rng), random_towers(n, rng)
        if sorted(init) != sorted(goal):
            out.append(blocks_world(n, init, goal))
    return out
