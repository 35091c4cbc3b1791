"""A tabletop blocks world: the plan lives in predicate space, execution in a continuous world state.

Geometry (the whole of it). The table is the segment [0, L]; block i has width ``w_i`` and unit height. A world
state gives each block its centre ``x_i`` and its level ``z_i`` (0 on the table, k when k blocks are below it), or
says the hand holds it. Obstacles are fixed intervals of the table, taller than any tower. A state is valid when

- every placed block's interval ``[x_i - w_i/2, x_i + w_i/2]`` lies in [0, L] and meets no obstacle;
- no two blocks of one level overlap (intervals that only touch do not overlap);
- every block above the table overlaps exactly one block of the level below, its support, with its centre within
  ``tolerance`` of the support's centre, and no block supports two.

The mapping function :func:`predicates` reads the predicates of the four-operator blocks world (``on(a,b)``,
``ontable(a)``, ``clear(a)``, ``holding(a)``, ``handempty``) off the geometry, so a tabletop problem's symbolic
abstraction is :func:`distirl.search.strips.blocks_world`. Lifted ``put-down(a)`` takes a centre x on the table and
``stack(a,b)`` a centre x over b's top face; ``pick-up`` and ``unstack`` take no parameter.
"""
from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from distirl.config import ConfigError
from distirl.search.strips import State, StripsProblem, Towers, blocks_world, random_towers

HELD = -1
"""The level of the block in the hand."""
_EPS = 1e-9


@dataclass(frozen=True)
class Tabletop:
    """The fixed geometry of one problem."""

    length: float
    """L: the table is [0, L]."""
    widths: tuple[float, ...]
    """Block widths, (n,)."""
    tolerance: float
    """Largest distance between the centres of a stacked block and its support."""
    obstacles: tuple[tuple[float, float], ...] = ()
    """Fixed ``(lo, hi)`` intervals of the table (the clutter), disjoint."""

    def __post_init__(self) -> None:
        if not self.length > 0:
            raise ConfigError(f"tabletop.length must be > 0, got {self.length}")
        if not self.widths or any(not 0 < w <= self.length for w in self.widths):
            raise ConfigError(f"tabletop widths must be in (0, {self.length}], got {list(self.widths)}")
        if not self.tolerance >= 0:
            raise ConfigError(f"tabletop.tolerance must be >= 0, got {self.tolerance}")
        spans = sorted(self.obstacles)
        if any(not 0 <= lo < hi <= self.length for lo, hi in spans) or any(
                a[1] > b[0] for a, b in zip(spans, spans[1:])):
            raise ConfigError(f"tabletop obstacles must be disjoint intervals of [0, {self.length}], got {spans}")


@dataclass(frozen=True)
class WorldState:
    """Where every block is."""

    x: tuple[float, ...]
    """Centre of each block, (n,); ``nan`` for the held block."""
    z: tuple[int, ...]
    """Level of each block, (n,): 0 on the table, k with k blocks below it, ``HELD`` in the hand."""

    def __post_init__(self) -> None:
        if len(self.x) != len(self.z):
            raise ValueError(f"WorldState: x has {len(self.x)} blocks, z has {len(self.z)}")
        if sum(z == HELD for z in self.z) > 1:
            raise ValueError("WorldState: the hand holds at most one block")

    @property
    def held(self) -> int | None:
        """The block in the hand, or None."""
        return next((i for i, z in enumerate(self.z) if z == HELD), None)


def overlap(lo_a: float, hi_a: float, lo_b: float, hi_b: float) -> bool:
    """Whether two open intervals overlap (touching ends do not)."""
    return lo_a < hi_b - _EPS and lo_b < hi_a - _EPS


def _span(world: Tabletop, i: int, x: float) -> tuple[float, float]:
    return x - world.widths[i] / 2, x + world.widths[i] / 2


def state_error(world: Tabletop, state: WorldState) -> str | None:
    """Why ``state`` is not physically valid (see the module docstring), or None if it is."""
    n = len(world.widths)
    if len(state.x) != n:
        raise ValueError(f"state has {len(state.x)} blocks, the world {n}")
    placed = [i for i in range(n) if state.z[i] != HELD]
    for i in placed:
        lo, hi = _span(world, i, state.x[i])
        if state.z[i] < 0 or not math.isfinite(state.x[i]):
            return f"block {i}: level {state.z[i]}, x {state.x[i]}"
        if lo < -_EPS or hi > world.length + _EPS:
            return f"block {i} leaves the table: [{lo:.3f}, {hi:.3f}]"
        if any(overlap(lo, hi, a, b) for a, b in world.obstacles):
            return f"block {i} meets an obstacle"
    supports: dict[int, int] = {}
    for i in placed:
        lo, hi = _span(world, i, state.x[i])
        for j in placed:
            if j != i and state.z[j] == state.z[i] and overlap(lo, hi, *_span(world, j, state.x[j])):
                return f"blocks {i} and {j} overlap"
        if state.z[i] > 0:
            below = [j for j in placed
                     if state.z[j] == state.z[i] - 1 and overlap(lo, hi, *_span(world, j, state.x[j]))]
            if len(below) != 1:
                return f"block {i} rests on {len(below)} blocks"
            if abs(state.x[i] - state.x[below[0]]) > world.tolerance + _EPS:
                return f"block {i} is off-centre on block {below[0]} by {abs(state.x[i] - state.x[below[0]]):.3f}"
            if below[0] in supports:
                return f"block {below[0]} supports two blocks"
            supports[below[0]] = i
    return None


def block_names(n: int) -> list[str]:
    """The block names :func:`blocks_world` uses."""
    return [chr(ord("a") + i) if n <= 26 else f"b{i}" for i in range(n)]


def predicates(world: Tabletop, state: WorldState) -> frozenset[str]:
    """The mapping function: the blocks-world atoms that hold in the (valid) world state ``state``."""
    n, names = len(world.widths), block_names(len(world.widths))
    held = state.held
    out = {"handempty"} if held is None else {f"holding({names[held]})"}
    for a in range(n):
        if a == held:
            continue
        lo, hi = _span(world, a, state.x[a])
        if state.z[a] == 0:
            out.add(f"ontable({names[a]})")
        covered = False
        for b in range(n):
            if b == a or b == held or not overlap(lo, hi, *_span(world, b, state.x[b])):
                continue
            if state.z[b] == state.z[a] - 1:
                out.add(f"on({names[a]},{names[b]})")
            covered |= state.z[b] == state.z[a] + 1
        if not covered:
            out.add(f"clear({names[a]})")
    return frozenset(out)


def symbolic_state(problem: StripsProblem, world: Tabletop, state: WorldState) -> State:
    """The STRIPS state (atom indices of ``problem``) that :func:`predicates` maps ``state`` to."""
    return frozenset(problem.atoms.index(p) for p in predicates(world, state))


_OP = re.compile(r"^(pick-up|put-down|unstack|stack)\((\w+)(?:,(\w+))?\)$")


def lifted_actions(problem: StripsProblem) -> list[tuple[str, int, int | None]]:
    """``(kind, block, support)`` of each blocks-world operator: ``stack(b,c)`` -> ``("stack", 1, 2)``."""
    names = block_names(sum(1 for atom in problem.atoms if atom.startswith("ontable(")))
    out = []
    for op in problem.operators:
        kind, a, b = _OP.match(op.name).groups()
        out.append((kind, names.index(a), None if b is None else names.index(b)))
    return out


def takes_parameter(kind: str) -> bool:
    """Whether a lifted action needs a table position (``put-down``, ``stack``)."""
    return kind in ("put-down", "stack")


def apply_action(state: WorldState, kind: str, a: int, b: int | None, x: float | None) -> WorldState:
    """The world state after one grounded action (no validity check): picks lift ``a`` into the hand, ``put-down``
    sets it on the table at centre ``x``, ``stack`` on ``b`` at centre ``x``."""
    xs, zs = list(state.x), list(state.z)
    if kind in ("pick-up", "unstack"):
        xs[a], zs[a] = math.nan, HELD
    elif kind == "put-down":
        xs[a], zs[a] = float(x), 0
    else:
        xs[a], zs[a] = float(x), state.z[b] + 1
    return WorldState(tuple(xs), tuple(zs))


def placement_ok(world: Tabletop, state: WorldState, a: int, b: int | None, x: float) -> bool:
    """One motion-feasibility check: may the held block ``a`` go down at centre ``x`` on the table (``b`` None) or
    on block ``b``, leaving a valid state? Equal to ``state_error(...) is None`` on the successor of a valid state."""
    lo, hi = _span(world, a, x)
    if lo < -_EPS or hi > world.length + _EPS or any(overlap(lo, hi, o, p) for o, p in world.obstacles):
        return False
    level = 0 if b is None else state.z[b] + 1
    if b is not None and abs(x - state.x[b]) > world.tolerance + _EPS:
        return False
    for c, zc in enumerate(state.z):
        if c == a or zc == HELD or not overlap(lo, hi, *_span(world, c, state.x[c])):
            continue
        if zc in (level, level + 1) or (zc == level - 1 and c != b):
            return False
    if b is not None and not overlap(lo, hi, *_span(world, b, state.x[b])):
        return False
    return True


def parameter_range(world: Tabletop, state: WorldState, a: int, b: int | None) -> tuple[float, float]:
    """Where a sampled centre is drawn from: ``[w_a/2, L - w_a/2]`` on the table, b's top face on ``b``."""
    if b is None:
        return world.widths[a] / 2, world.length - world.widths[a] / 2
    return state.x[b] - world.widths[b] / 2, state.x[b] + world.widths[b] / 2


def free_length(lo: float, hi: float, width: float, blockers: Sequence[tuple[float, float]]) -> float:
    """The measure of the centres c in [lo, hi] at which ``[c - width/2, c + width/2]`` meets none of ``blockers``:
    [lo, hi] minus the union of the open intervals ``(b_lo - width/2, b_hi + width/2)``."""
    cuts = sorted((max(lo, b_lo - width / 2), min(hi, b_hi + width / 2)) for b_lo, b_hi in blockers)
    free, edge = 0.0, lo
    for cut_lo, cut_hi in cuts:
        if cut_hi <= cut_lo:
            continue
        free += max(0.0, cut_lo - edge)
        edge = max(edge, cut_hi)
    return free + max(0.0, hi - edge)


def table_placement_probability(world: Tabletop, state: WorldState, a: int) -> float:
    """p: the chance that a centre drawn uniformly from ``[w_a/2, L - w_a/2]`` puts the held block ``a`` down
    collision-free, free length / available length; the blockers are the obstacles and the blocks of levels 0 and
    1 (a block put under a level-1 block would give it two supports)."""
    lo, hi = parameter_range(world, state, a, None)
    if hi <= lo:                                           # a block as wide as the table: one centre
        return float(placement_ok(world, state, a, None, lo))
    return free_length(lo, hi, world.widths[a], _table_blockers(world, state, a)) / (hi - lo)


def _table_blockers(world: Tabletop, state: WorldState, a: int) -> list[tuple[float, float]]:
    return list(world.obstacles) + [_span(world, c, state.x[c]) for c, zc in enumerate(state.z)
                                    if c != a and zc in (0, 1)]


@dataclass(frozen=True)
class TabletopProblem:
    """A world, its initial state and a symbolic goal (a blocks-world configuration; positions are free)."""

    world: Tabletop
    """Geometry."""
    init: WorldState
    """Initial world state (valid, hand empty)."""
    symbolic: StripsProblem
    """The symbolic abstraction: the blocks world from ``predicates(init)`` to the goal towers."""

    def __post_init__(self) -> None:
        error = state_error(self.world, self.init)
        if error is not None:
            raise ConfigError(f"TabletopProblem.init: {error}")
        if symbolic_state(self.symbolic, self.world, self.init) != self.symbolic.init:
            raise ConfigError("TabletopProblem.symbolic: its initial state is not predicates(init)")


def place_towers(world: Tabletop, towers: Towers, rng: np.random.Generator, *, tries: int = 200) -> WorldState | None:
    """A valid world state holding ``towers``: bottoms at uniform table positions, each block above within half the
    tolerance of its support's centre; None if ``tries`` draws all collide."""
    n = len(world.widths)
    for _ in range(tries):
        xs, zs = [0.0] * n, [0] * n
        for tower in towers:
            lo, hi = parameter_range(world, WorldState(tuple(xs), tuple(zs)), tower[0], None)
            xs[tower[0]] = float(rng.uniform(lo, hi))
            for level, (below, block) in enumerate(zip(tower, tower[1:]), start=1):
                xs[block] = xs[below] + float(rng.uniform(-world.tolerance / 2, world.tolerance / 2))
                zs[block] = level
        state = WorldState(tuple(xs), tuple(zs))
        if state_error(world, state) is None:
            return state
    return None


def random_obstacles(length: float, covered: float, count: int, rng: np.random.Generator,
                     *, tries: int = 1000) -> tuple[tuple[float, float], ...]:
    """``count`` disjoint obstacles of equal width covering ``covered`` of [0, L] in all, at uniform positions."""
    if covered <= 0 or count == 0:
        return ()
    width = covered / count
    for _ in range(tries):
        lows = np.sort(rng.uniform(0, length - width, size=count))
        if np.all(np.diff(lows) >= width):
            return tuple((float(lo), float(lo) + width) for lo in lows)
    raise ConfigError(f"tabletop.clutter: cannot place {count} obstacles covering {covered:.2f} of {length}")


def random_tabletop_problem(*, blocks: int, length: float, width_range: tuple[float, float], tolerance: float,
                            clutter: float, obstacles: int, rng: np.random.Generator) -> TabletopProblem:
    """A random problem: widths uniform in ``width_range``, obstacles covering ``clutter * length``, random initial
    towers at random valid positions and a different random goal configuration."""
    for _ in range(1000):
        widths = tuple(float(w) for w in rng.uniform(*width_range, size=blocks))
        world = Tabletop(length, widths, tolerance, random_obstacles(length, clutter * length, obstacles, rng))
        init_towers, goal_towers = random_towers(blocks, rng), random_towers(blocks, rng)
        if sorted(init_towers) == sorted(goal_towers):
            continue
        init = place_towers(world, init_towers, rng)
        if init is not None:
            return TabletopProblem(world, init, blocks_world(blocks, init_towers, goal_towers))
    raise ConfigError(f"tabletop.clutter: {clutter} leaves no room for the initial towers of {blocks} blocks")


Step = tuple[int, float | None]
"""A grounded action: an operator index of the symbolic problem and the centre x of a put-down or stack (else
None)."""


def execute_plan(problem: TabletopProblem, plan: Sequence[Step]) -> WorldState:
    """Run ``plan`` in the geometry from the initial state and return the final state; a ValueError names the first
    step whose symbolic preconditions do not hold in the mapped state, whose successor is not a valid state, or
    whose successor does not map to the operator's STRIPS successor, or says the end state is no goal."""
    sym, world, state = problem.symbolic, problem.world, problem.init
    actions = lifted_actions(sym)
    for step, (op, x) in enumerate(plan):
        kind, a, b = actions[op]
        held = symbolic_state(sym, world, state)
        operator = sym.operators[op]
        if not operator.pre <= held:
            raise ValueError(f"step {step} ({operator.name}): preconditions do not hold")
        if takes_parameter(kind) != (x is not None):
            raise ValueError(f"step {step} ({operator.name}): parameter {x!r}")
        state = apply_action(state, kind, a, b, x)
        error = state_error(world, state)
        if error is not None:
            raise ValueError(f"step {step} ({operator.name} at {x}): {error}")
        if symbolic_state(sym, world, state) != (held - operator.delete) | operator.add:
            raise ValueError(f"step {step} ({operator.name}): the world does not map to its symbolic successor")
    if not sym.is_goal(symbolic_state(sym, world, state)):
        raise ValueError("the plan ends in a state that is not a goal")
    return state


def is_valid_grounded_plan(problem: TabletopProblem, plan: Sequence[Step]) -> bool:
    """Whether :func:`execute_plan` runs ``plan`` to a goal without an error."""
    try:
        execute_plan(problem, plan)
    except ValueError:
        return False
    return True
