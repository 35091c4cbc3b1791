"""FF's enforced hill-climbing: helpful actions and the search counts on a hand-traced blocks problem, valid plans on
small problems, and the fallback to best-first search on a problem built to trap EHC in a dead end."""
from __future__ import annotations

import json

import pytest

from distirl.config import ConfigError
from distirl.search.ff import enforced_hill_climbing, helpful_actions
from distirl.search.graph_search import breadth_first, goal_distances
from distirl.search.heuristics import h_ff, relaxed_plan, relaxed_plan_layers
from distirl.search.strips import Operator, StripsProblem, blocks_world, is_valid_plan, random_blocks_problems


def _tower_from_the_table() -> StripsProblem:
    # a, b, c on the table; goal the tower a, b, c (a at the bottom); optimum 4: pick-up(b), stack(b,a), pick-up(c),
    # stack(c,b)
    return blocks_world(3, ((0,), (1,), (2,)), ((0, 1, 2),))


def test_helpful_actions_add_a_goal_of_the_relaxed_plans_first_layer():
    problem = _tower_from_the_table()
    chosen, goals = relaxed_plan_layers(problem, problem.init)
    names = [op.name for op in problem.operators]
    assert {problem.atoms[g] for g in goals[1]} == {"holding(b)", "holding(c)"}
    assert sorted(names[i] for i in chosen[0]) == ["pick-up(b)", "pick-up(c)"]
    assert [names[i] for i in helpful_actions(problem, problem.init)] == ["pick-up(b)", "pick-up(c)"]
    assert h_ff(problem, problem.init) == 4 == len(relaxed_plan(problem, problem.init))


def test_helpful_actions_cut_ehcs_search_on_a_hand_traced_problem():
    """By hand, h_FF = 4 at the start. Holding b or c is still 4 (the relaxed plan puts it back down), so the first
    breadth-first search expands the start and holding(b), whose stack(b,a) reaches h = 2; then pick-up(c) (h = 1)
    and stack(c,b) each improve at once. With helpful actions: the start offers pick-up(b), pick-up(c) (2
    generated), holding(b) offers put-down(b) (the start again) and stack(b,a), then one move each: 4 expanded, 6
    generated. Without: pick-up(a) is generated too and holding(a) expanded (put-down, stack(a,b), stack(a,c)), and
    the last two states offer unstack(b,a) and put-down(c) besides: 5 expanded, 11 generated."""
    problem = _tower_from_the_table()
    pruned = enforced_hill_climbing(problem, helpful=True, fallback=False)
    full = enforced_hill_climbing(problem, helpful=False, fallback=False)
    assert (pruned.search.expanded, pruned.search.generated) == (4, 6)
    assert (full.search.expanded, full.search.generated) == (5, 11)
    assert pruned.search.cost == full.search.cost == 4 and is_valid_plan(problem, pruned.search.plan)
    assert not pruned.fell_back and not full.fell_back


def test_ehc_plans_are_valid_and_no_shorter_than_the_optimum():
    for problem in random_blocks_problems(4, 5, seed=20) + random_blocks_problems(5, 4, seed=21):
        optimum = goal_distances(problem)[problem.init]
        for helpful in (True, False):
            found = enforced_hill_climbing(problem, helpful=helpful)
            assert found.search.solved and is_valid_plan(problem, found.search.plan)
            assert found.search.cost >= optimum


def _op(name: str, pre: set[int], add: set[int], delete: set[int] = frozenset()) -> Operator:
    return Operator(name, frozenset(pre), frozenset(add), frozenset(delete))


def _dead_end() -> StripsProblem:
    """Goal {a, b}. ``trap`` gives one f, and each of mk_a, mk_b uses it up: the relaxation (which never uses
    anything up) rates the state after trap h = 2, better than the start's 3, but from it the goal is unreachable.
    The real plan is long1, long2, long3."""
    s, f, s1, s2, a, b = range(6)
    ops = (_op("trap", {s}, {f}, {s}), _op("long1", {s}, {s1}, {s}), _op("mk_a", {f}, {a}, {f}),
           _op("mk_b", {f}, {b}, {f}), _op("long2", {s1}, {s2}, {s1}), _op("long3", {s2}, {a, b}, {s2}))
    return StripsProblem(("s", "f", "s1", "s2", "a", "b"), ops, frozenset({s}), frozenset({a, b}))


@pytest.mark.parametrize("helpful", [True, False])
def test_the_fallback_makes_ehc_complete_on_a_dead_end(helpful):
    problem = _dead_end()
    assert h_ff(problem, problem.init) == 3 and h_ff(problem, frozenset({1})) == 2
    stuck = enforced_hill_climbing(problem, helpful=helpful, fallback=False)
    assert not stuck.search.solved and stuck.ehc_expanded == 2          # the start, then the trap state
    found = enforced_hill_climbing(problem, helpful=helpful)
    assert found.fell_back and is_valid_plan(problem, found.search.plan)
    assert found.search.cost == breadth_first(problem).cost == 3


def test_the_search_job_runs_ehc_and_counts_its_fallbacks(tmp_path):
    from distirl.jobs import JobContext
    from distirl.jobs.search import PlannersConfig
    from distirl.jobs.training import run_training
    from distirl.runs import read_rows

    config = tmp_path / "search.yaml"
    config.write_text("job: search\nrun: {name: s}\ndomain: {blocks: 4, problems: 3}\n"
                      "search: {planners: ['ehc(h_ff)', 'ehc_all(h_ff)']}\n")
    folder = run_training(config, [], out=tmp_path, ctx=JobContext(serial=True, progress=False))
    summary = json.loads((folder / "summary.json").read_text())
    rows = read_rows(folder / "metrics.csv")
    assert summary["ehc_h_ff_solved"] == summary["ehc_all_h_ff_solved"] == 3
    assert summary["ehc_h_ff_fallbacks"] == summary["ehc_all_h_ff_fallbacks"] == 0
    assert all(r["ehc_h_ff_cost"] >= r["optimal_cost"] for r in rows)
    with pytest.raises(ConfigError, match=r"search\.planners\[0\].*needs a heuristic"):
        PlannersConfig(planners=("ehc",))
