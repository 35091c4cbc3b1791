"""The tabletop comparison: random problems at several levels of table clutter, every grounding strategy on each,
every plan executed in the geometry, and its length against the symbolic optimum (breadth-first search in
predicate space, blind to the geometry)."""
from __future__ import annotations

import time
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from distirl.config import ConfigError
from distirl.search.graph_search import breadth_first
from distirl.search.grounding import GroundingResult, check_strategy, run_strategy
from distirl.search.tabletop import TabletopProblem, execute_plan, random_tabletop_problem


@dataclass(frozen=True)
class TabletopConfig:
    """``tabletop:``, the geometry of the random problems and the strategies compared (``domain.kind: tabletop``)."""

    length: float = 14.0
    """L: the table is [0, L]."""
    width_range: tuple[float, float] = (1.0, 2.0)
    """Block widths are uniform in this range."""
    tolerance: float = 0.2
    """Largest distance between a stacked block's centre and its support's."""
    clutter: tuple[float, ...] = (0.0, 0.15, 0.3, 0.45)
    """Levels of clutter: the share of the table fixed obstacles cover; ``domain.problems`` problems at each."""
    obstacles: int = 3
    """Obstacles of equal width that share the clutter, at random places."""
    strategies: tuple[str, ...] = ("grid(7)", "sampled_bfs(10)", "lazy(50)", "greedy(50)")
    """Grounding strategies: ``grid(K)``, ``sampled_bfs(N)``, ``lazy(M)``, ``greedy(M)``."""
    max_expansions: int = 20_000
    """Search nodes one strategy may expand per problem (per symbolic plan, for lazy grounding)."""
    max_replans: int = 20
    """Symbolic replans lazy grounding may make per problem."""
    resolution: float = 1.0
    """Cell width of sampled breadth-first search's duplicate test."""

    def __post_init__(self) -> None:
        lo, hi = self.width_range
        if not 0 < lo <= hi <= self.length:
            raise ConfigError(f"tabletop.width_range must satisfy 0 < low <= high <= tabletop.length "
                              f"({self.length}), got {list(self.width_range)}")
        if not 0 <= self.tolerance <= lo / 2:
            raise ConfigError(f"tabletop.tolerance must be in [0, width_range low / 2 = {lo / 2}], got "
                              f"{self.tolerance}")
        if not self.clutter or any(not 0 <= c < 1 for c in self.clutter) or len(set(self.clutter)) < len(
                self.clutter):
            raise ConfigError(f"tabletop.clutter must be distinct shares in [0, 1), got {list(self.clutter)}")
        if self.obstacles < 1:
            raise ConfigError(f"tabletop.obstacles must be >= 1, got {self.obstacles}")
        if not self.strategies:
            raise ConfigError("tabletop.strategies: name at least one strategy")
        for i, spec in enumerate(self.strategies):
            check_strategy(spec, f"tabletop.strategies[{i}]")
        if len(set(self.strategies)) != len(self.strategies):
            raise ConfigError(f"tabletop.strategies: a strategy is listed twice: {list(self.strategies)}")
        if self.max_expansions < 1:
            raise ConfigError(f"tabletop.max_expansions must be >= 1, got {self.max_expansions}")
        if self.max_replans < 0:
            raise ConfigError(f"tabletop.max_replans must be >= 0, got {self.max_replans}")
        if not self.resolution > 0:
            raise ConfigError(f"tabletop.resolution must be > 0, got {self.resolution}")


def strategy_label(spec: str) -> str:
    """A metrics-column name for a strategy spec: ``lazy(50)`` -> ``lazy_50``."""
    return spec.replace("(", "_").replace(")", "")


def clutter_label(clutter: float) -> str:
    """``clutter30`` for a clutter share of 0.3."""
    return f"clutter{round(100 * clutter)}"


def tabletop_problems(cfg: TabletopConfig, blocks: int, count: int, clutter: float, seed: int) -> list[TabletopProblem]:
    """``count`` random problems of ``blocks`` blocks at one clutter level, drawn from ``seed``."""
    rng = np.random.default_rng([seed, round(1000 * clutter)])
    return [random_tabletop_problem(blocks=blocks, length=cfg.length, width_range=cfg.width_range,
                                    tolerance=cfg.tolerance, clutter=clutter, obstacles=cfg.obstacles, rng=rng)
            for _ in range(count)]


@dataclass(frozen=True)
class Attempt:
    """One strategy on one problem."""

    result: GroundingResult
    """What it found and the checks and expansions it spent."""
    seconds: float
    """Wall time."""


def solve_all(cfg: TabletopConfig, problem: TabletopProblem, seed: int, index: int) -> dict[str, Attempt]:
    """Every strategy of ``cfg`` on ``problem`` (each with its own random stream); a RuntimeError if a returned
    plan fails when executed in the geometry."""
    out = {}
    for spec in cfg.strategies:
        rng = np.random.default_rng([seed, index, zlib.crc32(spec.encode())])
        t = time.perf_counter()
        result = run_strategy(spec, problem, rng, max_expansions=cfg.max_expansions, max_replans=cfg.max_replans,
                              resolution=cfg.resolution)
        seconds = time.perf_counter() - t
        if result.plan is not None:
            try:
                execute_plan(problem, result.plan)
            except ValueError as exc:
                raise RuntimeError(f"strategy {spec} returned a plan that fails in the geometry on problem "
                                   f"{index}: {exc}") from None
        out[spec] = Attempt(result, seconds)
    return out


def problem_row(optimum: float, attempts: dict[str, Attempt]) -> dict[str, Any]:
    """One metrics row: the symbolic optimum and, per strategy, solved, plan length, checks, expansions, ms."""
    row: dict[str, Any] = {"optimal_cost": optimum}
    for spec, a in attempts.items():
        name = strategy_label(spec)
        row |= {f"{name}_solved": int(a.result.solved),
                f"{name}_length": len(a.result.plan) if a.result.solved else float("inf"),
                f"{name}_checks": a.result.checks, f"{name}_expanded": a.result.expanded,
                f"{name}_ms": 1e3 * a.seconds}
    return row


def summarise(prefix: str, optima: list[float], attempts: list[dict[str, Attempt]]) -> dict[str, Any]:
    """Per strategy over these problems: ``<prefix><label>_solved``, ``_optimal`` (plans of the symbolic optimum's
    length), ``_cost_ratio`` (median length / optimum, solved only), ``_checks``, ``_expanded``, ``_ms`` (medians);
    and ``<prefix>any_solved``."""
    out: dict[str, Any] = {}
    opt = np.array(optima)
    any_solved = np.zeros(len(optima), bool)
    for spec in attempts[0]:
        name, runs = prefix + strategy_label(spec), [a[spec] for a in attempts]
        lengths = np.array([len(r.result.plan) if r.result.solved else np.inf for r in runs])
        solved = np.isfinite(lengths)
        any_solved |= solved
        out[f"{name}_solved"] = int(solved.sum())
        out[f"{name}_optimal"] = int((lengths == opt).sum())
        out[f"{name}_cost_ratio"] = float(np.median(lengths[solved] / opt[solved])) if solved.any() else None
        out[f"{name}_checks"] = float(np.median([r.result.checks for r in runs]))
        out[f"{name}_expanded"] = float(np.median([r.result.expanded for r in runs]))
        out[f"{name}_ms"] = float(np.median([1e3 * r.seconds for r in runs]))
    out[f"{prefix}any_solved"] = int(any_solved.sum())
    return out


def symbolic_optimum(problem: TabletopProblem) -> float:
    """The fewest steps in predicate space, geometry ignored (breadth-first search on the symbolic problem)."""
    cost = breadth_first(problem.symbolic).cost
    if cost == float("inf"):
        raise RuntimeError("a random tabletop problem has no symbolic plan")
    return cost
