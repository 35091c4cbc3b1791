"""The ``search`` job: classical planners on random blocks-world problems, each plan scored against the optimum.

Breadth-first search gives every problem's optimal plan length; each configured planner then solves the same
problems and the run records its plan cost, states expanded and time. LRTA* also records how many trials it
took to converge. ``atomic.problems > 0`` adds iterated width on every single-atom goal of that many problems
(the width of a goal is the least k for which IW(k) solves it optimally). EHC also records how often it fell
back to best-first search.

``domain.kind: tabletop`` solves random tabletop problems instead (distirl/search/tabletop.py): ``domain.problems``
at each clutter level of ``tabletop.clutter``, every grounding strategy of ``tabletop.strategies`` on each, every
plan executed in the geometry, its length against the symbolic optimum.

The run folder holds ``metrics.csv`` (a row per problem), ``planners.png`` (tabletop: ``tabletop.png``) and
``summary.json``: per planner ``<label>_solved``, ``<label>_optimal``, ``<label>_cost_ratio``, ``<label>_expanded``,
``<label>_ms`` (EHC: ``<label>_fallbacks``); per tabletop strategy the same and ``<label>_checks``, over all
problems and, prefixed ``clutter<percent>_``, per clutter level, with ``[clutter<percent>_]any_solved``.
"""
from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from distirl.config import ConfigError, RunConfig
from distirl.jobs import Job, JobContext
from distirl.runs import STEP_KEYS
from distirl.search.ff import enforced_hill_climbing
from distirl.search.graph_search import (
    SearchResult,
    astar,
    breadth_first,
    greedy_best_first,
    iterative_width,
    iw,
    serialized_iw,
)
from distirl.search.graphplan import graphplan
from distirl.search.heuristics import HEURISTICS
from distirl.search.lrta import LRTAConfig, lrta_star
from distirl.search.strips import StripsProblem, is_valid_plan, random_blocks_problems
from distirl.search.tabletop_compare import (
    Attempt,
    TabletopConfig,
    clutter_label,
    problem_row,
    solve_all,
    strategy_label,
    summarise,
    symbolic_optimum,
    tabletop_problems,
)

_SPEC = re.compile(r"^(bfs|graphplan|astar|gbfs|iw|iterative_width|siw|lrta|ehc|ehc_all)(?:\((\w+)\))?$")
_TAKES_HEURISTIC = ("astar", "gbfs", "lrta", "ehc", "ehc_all")
_TAKES_WIDTH = ("iw", "iterative_width", "siw")


def check_planner(spec: str, key: str) -> None:
    """Raise a ConfigError naming ``key`` unless ``spec`` is ``bfs``, ``graphplan``, ``astar(H)``, ``gbfs(H)``,
    ``lrta(H)``, ``ehc(H)`` (FF's enforced hill-climbing with helpful actions), ``ehc_all(H)`` (without them) (H a
    heuristic name), ``iw(K)``, ``iterative_width(K)`` or ``siw(K)`` (K >= 1)."""
    m = _SPEC.match(spec)
    usage = (f"bfs, graphplan, astar(H), gbfs(H), lrta(H), ehc(H), ehc_all(H) with H in {sorted(HEURISTICS)}, iw(K), "
             "iterative_width(K), siw(K)")
    if m is None:
        raise ConfigError(f"{key}: unknown planner {spec!r}; planners: {usage}")
    kind, arg = m.groups()
    if kind in _TAKES_HEURISTIC and arg not in HEURISTICS:
        raise ConfigError(f"{key}: {spec!r} needs a heuristic in {sorted(HEURISTICS)}")
    if kind in _TAKES_WIDTH and not (arg is not None and arg.isdigit() and int(arg) >= 1):
        raise ConfigError(f"{key}: {spec!r} needs a width K >= 1, as in iw(1)")
    if kind in ("bfs", "graphplan") and arg is not None:
        raise ConfigError(f"{key}: {kind} takes no argument, got {spec!r}")


def label(spec: str) -> str:
    """A metrics-column name for a planner spec: ``astar(h_max)`` -> ``astar_h_max``."""
    return spec.replace("(", "_").replace(")", "")


@dataclass(frozen=True)
class BlocksDomainConfig:
    """Which random problems to solve."""

    kind: Literal["blocks", "tabletop"] = "blocks"
    """``blocks``: the planners of ``search`` on blocks-world problems; ``tabletop``: the grounding strategies of
    ``tabletop`` on tabletop problems (whose symbolic domain is the blocks world)."""
    blocks: int = 6
    """Blocks per problem (the reachable states grow as 7,057 at 6 blocks, 65,990 at 7)."""
    problems: int = 20
    """Problems with a random initial and goal configuration, drawn from ``run.seed`` (tabletop: at each clutter
    level)."""

    def __post_init__(self) -> None:
        if not 2 <= self.blocks <= 10:
            raise ConfigError(f"domain.blocks must be in [2, 10] (one block has a single configuration), got "
                              f"{self.blocks}")
        if self.problems < 1:
            raise ConfigError(f"domain.problems must be >= 1, got {self.problems}")


@dataclass(frozen=True)
class PlannersConfig:
    """The planners to compare and their budget."""

    planners: tuple[str, ...] = ("graphplan", "astar(h_max)", "astar(blind)", "gbfs(h_ff)", "gbfs(h_add)",
                                 "iterative_width(3)", "siw(3)", "lrta(h_max)")
    """Planner specs: ``bfs``, ``graphplan``, ``astar(H)``, ``gbfs(H)``, ``lrta(H)``, ``ehc(H)``, ``ehc_all(H)``,
    ``iw(K)``, ``iterative_width(K)``, ``siw(K)``."""
    max_expansions: int = 500_000
    """States a graph search may expand per problem."""
    max_levels: int = 100
    """Planning-graph layers GRAPHPLAN may build per problem."""

    def __post_init__(self) -> None:
        if not self.planners:
            raise ConfigError("search.planners: name at least one planner")
        for i, spec in enumerate(self.planners):
            check_planner(spec, f"search.planners[{i}]")
        if len(set(self.planners)) != len(self.planners):
            raise ConfigError(f"search.planners: a planner is listed twice: {list(self.planners)}")
        if self.max_expansions < 1:
            raise ConfigError(f"search.max_expansions must be >= 1, got {self.max_expansions}")
        if self.max_levels < 1:
            raise ConfigError(f"search.max_levels must be >= 1, got {self.max_levels}")


@dataclass(frozen=True)
class AtomicGoalsConfig:
    """Iterated width on single-atom goals."""

    problems: int = 0
    """Problems of ``domain`` whose every atom becomes a goal of its own (0: skip)."""
    widths: tuple[int, ...] = (1, 2)
    """The k of each IW(k) to run on them."""

    def __post_init__(self) -> None:
        if self.problems < 0:
            raise ConfigError(f"atomic.problems must be >= 0, got {self.problems}")
        if not self.widths or any(k < 1 for k in self.widths):
            raise ConfigError(f"atomic.widths must be widths >= 1, got {list(self.widths)}")


@dataclass(frozen=True)
class SearchJobConfig:
    """``job: search``."""

    job: str = "search"
    """Job name."""
    run: RunConfig = field(default_factory=RunConfig)
    """Run folder; ``run.seed`` draws the problems."""
    domain: BlocksDomainConfig = field(default_factory=BlocksDomainConfig)
    """The blocks-world problems."""
    search: PlannersConfig = field(default_factory=PlannersConfig)
    """Planners and budget."""
    lrta: LRTAConfig = field(default_factory=LRTAConfig)
    """LRTA*'s trial budget."""
    atomic: AtomicGoalsConfig = field(default_factory=AtomicGoalsConfig)
    """Iterated width on atomic goals (of blocks-world problems, the tabletop's symbolic domain too)."""
    tabletop: TabletopConfig = field(default_factory=TabletopConfig)
    """Tabletop geometry and grounding strategies (``domain.kind: tabletop``)."""

    def unused_sections(self) -> dict[str, str]:
        """The section the domain kind leaves unused."""
        if self.domain.kind == "tabletop":
            return {"search": "domain.kind: blocks"}
        return {"tabletop": "domain.kind: tabletop"}


@dataclass(frozen=True)
class Outcome:
    """One planner on one problem."""

    cost: float
    """Plan cost (``inf`` when unsolved)."""
    expanded: int
    """States expanded (LRTA*: moves over all trials; GRAPHPLAN: planning-graph layers built)."""
    seconds: float
    """Wall time."""
    plan: tuple[int, ...] | None = None
    """Operator indices of the plan found."""
    trials: int | None = None
    """LRTA* only: trials run."""
    fallback: bool | None = None
    """EHC only: whether it fell back to best-first search."""


def _solve(spec: str, problem: StripsProblem, cfg: SearchJobConfig) -> Outcome:
    kind, arg = _SPEC.match(spec).groups()   # checked by PlannersConfig
    budget = cfg.search.max_expansions
    t = time.perf_counter()
    if kind == "graphplan":
        plan = graphplan(problem, max_levels=cfg.search.max_levels)
        cost = sum(problem.operators[i].cost for i in plan.plan) if plan.solved else float("inf")
        return Outcome(cost, plan.levels, time.perf_counter() - t, plan.plan)
    if kind == "lrta":
        res = lrta_star(problem, HEURISTICS[arg], cfg.lrta)
        moves = sum(int(c) for c in res.trial_costs if c < float("inf"))
        cost = res.trial_costs[-1] if res.converged else float("inf")
        return Outcome(cost, moves, time.perf_counter() - t, res.plan if res.converged else None, res.trials)
    if kind in ("ehc", "ehc_all"):
        res = enforced_hill_climbing(problem, HEURISTICS[arg], helpful=kind == "ehc", max_expansions=budget)
        return Outcome(res.search.cost, res.search.expanded, time.perf_counter() - t, res.search.plan,
                       fallback=res.fell_back)
    runners: dict[str, Callable[[], SearchResult]] = {
        "bfs": lambda: breadth_first(problem, max_expansions=budget),
        "astar": lambda: astar(problem, HEURISTICS[arg], max_expansions=budget),
        "gbfs": lambda: greedy_best_first(problem, HEURISTICS[arg], max_expansions=budget),
        "iw": lambda: iw(problem, int(arg), max_expansions=budget),
        "iterative_width": lambda: iterative_width(problem, int(arg), max_expansions=budget),
        "siw": lambda: serialized_iw(problem, int(arg), max_expansions=budget),
    }
    found = runners[kind]()
    return Outcome(found.cost, found.expanded, time.perf_counter() - t, found.plan)


def _atomic_widths(problems: list[StripsProblem], widths: tuple[int, ...], budget: int) -> dict[str, Any]:
    """For each atom kind (``on``, ``clear``, ...), the share of its single-atom goals each IW(k) solves
    optimally."""
    tally: dict[str, list[int]] = {}
    for base in problems:
        for g, name in enumerate(base.atoms):
            problem = base.with_goal(frozenset({g}))
            optimum = breadth_first(problem, max_expansions=budget).cost
            row = tally.setdefault(name.split("(")[0], [0] * (len(widths) + 1))
            row[-1] += 1
            for j, k in enumerate(widths):
                row[j] += int(iw(problem, k, max_expansions=budget).cost == optimum)
    out: dict[str, Any] = {}
    for kind, row in sorted(tally.items()):
        out[f"atomic_{kind}_goals"] = row[-1]
        for j, k in enumerate(widths):
            out[f"atomic_{kind}_iw{k}_optimal"] = row[j] / row[-1]
    return out


def run_search(cfg: SearchJobConfig, folder: Any, ctx: JobContext) -> dict[str, Any]:
    """Solve every problem with breadth-first search (the optimum) and each planner; log a row per problem."""
    if cfg.domain.kind == "tabletop":
        return run_tabletop(cfg, folder)
    problems = random_blocks_problems(cfg.domain.blocks, cfg.domain.problems, cfg.run.seed)
    results: dict[str, list[Outcome]] = {spec: [] for spec in cfg.search.planners}
    optima: list[float] = []
    for index, problem in enumerate(problems):
        reference = _solve("bfs", problem, cfg)
        if reference.cost == float("inf"):
            raise ConfigError(f"search.max_expansions: {cfg.search.max_expansions} states do not reach the goal of "
                              f"problem {index} by breadth-first search; raise it")
        optima.append(reference.cost)
        row: dict[str, Any] = {"optimal_cost": reference.cost, "bfs_expanded": reference.expanded}
        for spec in cfg.search.planners:
            out = _solve(spec, problem, cfg)
            if out.plan is not None and not is_valid_plan(problem, out.plan):
                raise RuntimeError(f"planner {spec} returned a plan that does not reach the goal of problem {index}")
            results[spec].append(out)
            name = label(spec)
            row |= {f"{name}_cost": out.cost, f"{name}_expanded": out.expanded, f"{name}_ms": 1e3 * out.seconds}
            if out.trials is not None:
                row[f"{name}_trials"] = out.trials
        folder.log(index, row)
    summary: dict[str, Any] = {"problems": len(problems), "blocks": cfg.domain.blocks,
                               "optimal_cost_median": float(np.median(optima)), "eval_return": None, "env_steps": 0}
    for spec, outs in results.items():
        name, costs = label(spec), np.array([o.cost for o in outs])
        solved = np.isfinite(costs)
        summary[f"{name}_solved"] = int(solved.sum())
        summary[f"{name}_optimal"] = int((costs == np.array(optima)).sum())
        summary[f"{name}_cost_ratio"] = float(np.median(costs[solved] / np.array(optima)[solved])) if solved.any() \
            else None
        summary[f"{name}_expanded"] = float(np.median([o.expanded for o in outs]))
        summary[f"{name}_ms"] = float(np.median([1e3 * o.seconds for o in outs]))
        if outs[0].trials is not None:
            summary[f"{name}_trials"] = float(np.median([o.trials for o in outs]))
        if outs[0].fallback is not None:
            summary[f"{name}_fallbacks"] = sum(o.fallback for o in outs)
    if cfg.atomic.problems:
        atomic = random_blocks_problems(cfg.domain.blocks, cfg.atomic.problems, cfg.run.seed + 1)
        summary |= _atomic_widths(atomic, cfg.atomic.widths, cfg.search.max_expansions)
    plot_planners(folder.path / "planners.png", results, optima, title=f"{cfg.domain.blocks}-block problems")
    return summary


def plot_planners(path: Any, results: dict[str, list[Outcome]], optima: list[float], *, title: str) -> None:
    """States expanded and plan cost over the optimum, one box per planner."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    axes[0].boxplot([[max(o.expanded, 1) for o in results[n]] for n in names], tick_labels=names)
    axes[0].set_yscale("log")
    axes[0].set_ylabel("states expanded (LRTA*: moves; GRAPHPLAN: layers)")
    ratios = [[o.cost / c for o, c in zip(results[n], optima, strict=True) if np.isfinite(o.cost)] for n in names]
    axes[1].boxplot(ratios, tick_labels=names)
    axes[1].axhline(1.0, color="k", lw=0.8, ls="--")
    axes[1].set_ylabel("plan cost / optimal cost (solved only)")
    for ax in axes:
        ax.tick_params(axis="x", rotation=30)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run_tabletop(cfg: SearchJobConfig, folder: Any) -> dict[str, Any]:
    """Every grounding strategy on ``domain.problems`` tabletop problems per clutter level; a row per problem."""
    tt, seed = cfg.tabletop, cfg.run.seed
    optima: dict[float, list[float]] = {}
    attempts: dict[float, list[dict[str, Attempt]]] = {}
    index = 0
    for clutter in tt.clutter:
        for problem in tabletop_problems(tt, cfg.domain.blocks, cfg.domain.problems, clutter, seed):
            optimum = symbolic_optimum(problem)
            tried = solve_all(tt, problem, seed, index)
            optima.setdefault(clutter, []).append(optimum)
            attempts.setdefault(clutter, []).append(tried)
            folder.log(index, {"clutter": clutter} | problem_row(optimum, tried))
            index += 1
    every_optimum = [o for c in tt.clutter for o in optima[c]]
    summary: dict[str, Any] = {"problems": index, "blocks": cfg.domain.blocks,
                               "optimal_cost_median": float(np.median(every_optimum)), "eval_return": None,
                               "env_steps": 0}
    summary |= summarise("", every_optimum, [a for c in tt.clutter for a in attempts[c]])
    for clutter in tt.clutter:
        summary |= summarise(f"{clutter_label(clutter)}_", optima[clutter], attempts[clutter])
    if cfg.atomic.problems:
        atomic = random_blocks_problems(cfg.domain.blocks, cfg.atomic.problems, cfg.run.seed + 1)
        summary |= _atomic_widths(atomic, cfg.atomic.widths, cfg.search.max_expansions)
    plot_tabletop(folder.path / "tabletop.png", tt, summary, title=f"{cfg.domain.blocks}-block tabletop problems, "
                  f"{cfg.domain.problems} per clutter level, seed {seed}")
    return summary


def plot_tabletop(path: Any, tt: TabletopConfig, summary: dict[str, Any], *, title: str) -> None:
    """Per strategy against clutter: problems solved, median feasibility checks, median plan length / optimum."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    xs = [100 * c for c in tt.clutter]
    for spec in tt.strategies:
        name = strategy_label(spec)
        keys = [f"{clutter_label(c)}_{name}" for c in tt.clutter]
        axes[0].plot(xs, [summary[k + "_solved"] for k in keys], "o-", label=spec)
        axes[1].plot(xs, [max(summary[k + "_checks"], 1) for k in keys], "o-", label=spec)
        axes[2].plot(xs, [summary[k + "_cost_ratio"] or np.nan for k in keys], "o-", label=spec)
    axes[0].plot(xs, [summary[f"{clutter_label(c)}_any_solved"] for c in tt.clutter], "k:", label="any strategy")
    axes[0].set_ylabel("problems solved")
    axes[1].set_yscale("log")
    axes[1].set_ylabel("motion-feasibility checks, median")
    axes[2].axhline(1.0, color="k", lw=0.8, ls="--")
    axes[2].set_ylabel("plan length / symbolic optimum, median (solved)")
    for ax in axes:
        ax.set_xlabel("clutter: % of the table under obstacles")
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


SUMMARY_KEYS = (*STEP_KEYS, "problems", "blocks", "optimal_cost_median", "*_solved", "*_optimal", "*_cost_ratio",
                "*_expanded", "*_ms", "*_trials", "*_fallbacks", "*_checks", "atomic_*_goals")
"""The summary numbers of :func:`run_search`: per planner or strategy label (tabletop: also per clutter level,
``clutter<percent>_<label>_*``) ``_solved``, ``_optimal``, ``_cost_ratio``, ``_expanded``, ``_ms`` and, where it has
them, ``_trials`` (LRTA*), ``_fallbacks`` (EHC), ``_checks`` (tabletop); ``[clutter<percent>_]any_solved``;
``atomic_<kind>_goals`` and ``atomic_<kind>_iw<k>_optimal``."""

JOB = Job(config_cls=SearchJobConfig, run=run_search, summary_keys=SUMMARY_KEYS)
