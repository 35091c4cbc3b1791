"""Lifted vs grounded planning on the tabletop: the mapping function, the closed-form placement probability and
the geometric number of draws to a valid placement, the feasibility check against the full validity test, and the
grounding strategies on hand-built problems whose answers are known."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from distirl.config import ConfigError
from distirl.search.graph_search import breadth_first
from distirl.search.grounding import (
    check_strategy,
    grid_search,
    lazy_grounding,
    run_strategy,
    sample_until_valid,
    symbolic_bfs,
)
from distirl.search.strips import blocks_world
from distirl.search.tabletop import (
    Tabletop,
    TabletopProblem,
    WorldState,
    apply_action,
    execute_plan,
    free_length,
    is_valid_grounded_plan,
    lifted_actions,
    parameter_range,
    placement_ok,
    predicates,
    random_tabletop_problem,
    state_error,
    table_placement_probability,
)
from distirl.search.tabletop_compare import TabletopConfig

NAN = math.nan


def test_the_mapping_function_reads_the_predicates_off_the_geometry():
    world = Tabletop(10.0, (1.0, 1.0, 2.0), 0.25)
    state = WorldState((2.0, 2.1, NAN), (0, 1, -1))                    # b on a, c in the hand
    assert state_error(world, state) is None
    assert predicates(world, state) == {"ontable(a)", "on(b,a)", "clear(b)", "holding(c)"}
    # c set down on the table at 5: clear; b moved off-centre is refused
    assert predicates(world, WorldState((2.0, 2.1, 5.0), (0, 1, 0))) == {
        "handempty", "ontable(a)", "on(b,a)", "clear(b)", "ontable(c)", "clear(c)"}
    assert "off-centre" in state_error(world, WorldState((2.0, 2.4, 5.0), (0, 1, 0)))
    # a wide block over two table blocks rests on both: no blocks-world state maps to that
    assert "rests on 2" in state_error(world, WorldState((2.0, 3.0, 2.5), (0, 0, 1)))
    assert "overlap" in state_error(world, WorldState((2.0, 2.5, 8.0), (0, 0, 0)))


def test_free_length_and_the_placement_probability_have_their_closed_form():
    # obstacles [2, 4] and [6, 8], a unit block: its centre may be in [0.5, 9.5] (9 long) but not within 0.5 of
    # an obstacle, which leaves [0.5, 1.5], [4.5, 5.5] and [8.5, 9.5]: free length 3, p = 3 / 9
    world = Tabletop(10.0, (1.0,), 0.25, ((2.0, 4.0), (6.0, 8.0)))
    held = WorldState((NAN,), (-1,))
    assert free_length(0.5, 9.5, 1.0, world.obstacles) == pytest.approx(3.0)
    assert table_placement_probability(world, held, 0) == pytest.approx(1 / 3)
    # the feasibility check agrees: the valid share of a fine grid of centres
    grid = np.linspace(0.5, 9.5, 90_001)
    assert np.mean([placement_ok(world, held, 0, None, x) for x in grid]) == pytest.approx(1 / 3, abs=1e-4)
    # a block overhanging its support blocks the table under it: c (width 2) on b spans [4.2, 6.2], so a unit
    # block's centre may not be in (3.7, 6.7): p = 6 / 9
    overhang = Tabletop(10.0, (1.0, 1.0, 2.0), 0.25)
    state = WorldState((NAN, 5.0, 5.2), (-1, 0, 1))
    assert table_placement_probability(overhang, state, 0) == pytest.approx(2 / 3)
    assert not placement_ok(overhang, state, 0, None, 6.0)           # touches b, but c would rest on a and b
    assert "rests on 2" in state_error(overhang, apply_action(state, "put-down", 0, None, 6.0))
    assert placement_ok(overhang, state, 0, None, 6.8)


def _mean_draws(world, state, a, b, seed, trials=5000):
    rng, draws = np.random.default_rng(seed), []
    for _ in range(trials):
        count = [0]

        def check(s, a_, b_, x):
            count[0] += 1
            return placement_ok(world, s, a_, b_, x)

        assert sample_until_valid(check, state, parameter_range(world, state, a, b), a, b, rng, 10_000) is not None
        draws.append(count[0])
    return float(np.mean(draws))


def test_draws_to_the_first_valid_placement_are_geometric_with_mean_one_over_p():
    # mean 1/p = 3 with a standard error of sqrt(1 - p) / p / sqrt(5000) = 0.035; seeds 0-19 stayed within 0.08
    world = Tabletop(10.0, (1.0,), 0.25, ((2.0, 4.0), (6.0, 8.0)))
    held = WorldState((NAN,), (-1,))
    p = table_placement_probability(world, held, 0)
    assert abs(_mean_draws(world, held, 0, None, seed=0) - 1 / p) < 0.15
    # stacking a unit block on a lone block of width 2: the centre is drawn over its top face (2 long) and must land
    # within the tolerance, p = 2 * 0.25 / 2, mean 4 (standard error 0.049; seeds 0-19 within 0.15)
    tower = Tabletop(10.0, (1.0, 2.0), 0.25)
    state = WorldState((NAN, 5.0), (-1, 0))
    assert abs(_mean_draws(tower, state, 0, 1, seed=0) - 4.0) < 0.25


def test_the_feasibility_check_agrees_with_the_full_validity_test():
    rng = np.random.default_rng(3)
    compared = 0
    for _ in range(6):
        problem = random_tabletop_problem(blocks=4, length=9.0, width_range=(1.0, 2.0), tolerance=0.3, clutter=0.2,
                                          obstacles=2, rng=rng)
        sym, world = problem.symbolic, problem.world
        actions = lifted_actions(sym)
        for op in sym.applicable(sym.init):                       # lift each clear block in turn
            kind, a, _ = actions[op]
            held = apply_action(problem.init, kind, a, None, None)
            for b in [None, *range(len(world.widths))]:
                if b == a or (b is not None and f"clear({'abcd'[b]})" not in predicates(world, held)):
                    continue
                for x in rng.uniform(*parameter_range(world, held, a, b), size=60):
                    nxt = apply_action(held, "put-down" if b is None else "stack", a, b, x)
                    assert placement_ok(world, held, a, b, x) == (state_error(world, nxt) is None)
                    compared += 1
    assert compared > 1000


def _cluttered_tower() -> TabletopProblem:
    # a on b at x = 9; obstacles leave one gap for a unit block, centres [3.75, 4.25] (p = 0.5 / 9)
    world = Tabletop(10.0, (1.0, 1.0), 0.25, ((0.0, 3.25), (4.75, 8.4)))
    return TabletopProblem(world, WorldState((9.0, 9.0), (1, 0)), blocks_world(2, ((1, 0),), ((0,), (1,))))


def test_a_grid_too_coarse_for_a_cluttered_table_fails_where_sampling_succeeds():
    problem = _cluttered_tower()
    coarse = grid_search(problem, 5, max_expansions=1000)       # slots 1, 3, 5, 7 meet obstacles; 9 is b's
    assert not coarse.solved
    assert (coarse.expanded, coarse.checks) == (2, 6)             # 5 slots, and stacking a back on b
    assert grid_search(problem, 20, max_expansions=1000).plan[1][1] == 3.75     # a slot in the gap
    for spec in ("sampled_bfs(200)", "lazy(200)", "greedy(200)"):
        found = run_strategy(spec, problem, np.random.default_rng(0), max_expansions=1000, max_replans=3,
                             resolution=1.0)
        assert found.solved and len(found.plan) == 2, spec
        assert 3.75 <= found.plan[1][1] <= 4.25 and is_valid_grounded_plan(problem, found.plan)


def test_executing_a_plan_catches_a_collision_and_a_wrong_parameter():
    problem = _cluttered_tower()
    unstack, put_down = 5, 1
    assert [problem.symbolic.operators[i].name for i in (unstack, put_down)] == ["unstack(a,b)", "put-down(a)"]
    execute_plan(problem, [(unstack, None), (put_down, 4.0)])
    with pytest.raises(ValueError, match=r"step 1 .*obstacle"):
        execute_plan(problem, [(unstack, None), (put_down, 5.0)])
    with pytest.raises(ValueError, match="step 1 .*parameter"):
        execute_plan(problem, [(unstack, None), (put_down, None)])
    with pytest.raises(ValueError, match="not a goal"):
        execute_plan(problem, [(unstack, None)])


def test_a_move_that_is_a_no_op_in_predicate_space_needs_search_over_world_states():
    # a (width 2) must go on b, but c stands 0.2 from b: a centred on b within 0.25 overhangs c and would rest on
    # both. Moving b or c away changes no predicate, so planning in predicate space cannot find it
    world = Tabletop(10.0, (2.0, 1.0, 1.0), 0.25)
    problem = TabletopProblem(world, WorldState((1.5, 5.0, 6.2), (0, 0, 0)),
                              blocks_world(3, ((0,), (1,), (2,)), ((1, 0), (2,))))
    assert breadth_first(problem.symbolic).cost == 2
    for spec in ("grid(10)", "sampled_bfs(10)"):
        found = run_strategy(spec, problem, np.random.default_rng(0), max_expansions=5000, max_replans=5,
                             resolution=1.0)
        assert found.solved and len(found.plan) == 4 and is_valid_grounded_plan(problem, found.plan), spec
    lazy = lazy_grounding(problem, 50, np.random.default_rng(0), max_replans=5, max_expansions=5000)
    assert not lazy.solved and lazy.checks == 50 and lazy.replans == 1
    assert not run_strategy("greedy(50)", problem, np.random.default_rng(0), max_expansions=5000, max_replans=5,
                            resolution=1.0).solved


def test_symbolic_replanning_avoids_a_forbidden_step():
    # goal on(a,b) from three table blocks: pick-up(a), stack(a,b); with pick-up(a) forbidden at the start, the
    # shortest detour stacks b on c first (putting a block back down returns to the forbidden state)
    problem = blocks_world(3, ((0,), (1,), (2,)), ((0, 1), (2,)))
    problem = problem.with_goal(frozenset({problem.atoms.index("on(a,b)")}))
    names = [op.name for op in problem.operators]
    plan, _ = symbolic_bfs(problem, problem.init, set(), 1000)
    assert [names[i] for i in plan] == ["pick-up(a)", "stack(a,b)"]
    plan, _ = symbolic_bfs(problem, problem.init, {(problem.init, names.index("pick-up(a)"))}, 1000)
    assert [names[i] for i in plan] == ["pick-up(b)", "stack(b,c)", "pick-up(a)", "stack(a,b)"]


def test_every_strategy_returns_executable_plans_no_shorter_than_the_symbolic_optimum():
    rng = np.random.default_rng(5)
    for clutter in (0.0, 0.2):
        for index in range(3):
            problem = random_tabletop_problem(blocks=4, length=12.0, width_range=(1.0, 2.0), tolerance=0.2,
                                              clutter=clutter, obstacles=3, rng=rng)
            optimum = breadth_first(problem.symbolic).cost
            for spec in ("grid(6)", "sampled_bfs(5)", "lazy(30)", "greedy(30)"):
                found = run_strategy(spec, problem, np.random.default_rng(index), max_expansions=5000,
                                     max_replans=10, resolution=1.0)
                if found.solved:
                    assert is_valid_grounded_plan(problem, found.plan), spec
                    assert len(found.plan) >= optimum, spec
    # on an empty table ten times wider than the blocks, lazy grounding keeps the symbolic optimum
    for index in range(3):
        problem = random_tabletop_problem(blocks=4, length=100.0, width_range=(1.0, 2.0), tolerance=0.2,
                                          clutter=0.0, obstacles=1, rng=rng)
        found = lazy_grounding(problem, 100, np.random.default_rng(index), max_replans=0, max_expansions=5000)
        assert found.solved and len(found.plan) == breadth_first(problem.symbolic).cost


@pytest.mark.parametrize("spec", ["grid(0)", "grid", "lazy(x)", "rrt(3)"])
def test_a_bad_strategy_names_its_key(spec):
    with pytest.raises(ConfigError, match=r"tabletop\.strategies\[1\].*unknown grounding strategy"):
        TabletopConfig(strategies=("lazy(5)", spec))
    with pytest.raises(ConfigError, match="k.y"):
        check_strategy(spec, "k.y")


def test_tabletop_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="tabletop.tolerance"):
        TabletopConfig(tolerance=0.6)
    with pytest.raises(ConfigError, match="tabletop.clutter"):
        TabletopConfig(clutter=(0.2, 1.0))
    with pytest.raises(ConfigError, match="tabletop.width_range"):
        TabletopConfig(width_range=(2.0, 1.0))


def test_the_search_job_compares_the_strategies_on_tabletop_problems(tmp_path):
    from distirl.jobs import JobContext
    from distirl.jobs.training import run_training
    from distirl.runs import read_rows

    config = tmp_path / "tabletop.yaml"
    config.write_text("job: search\nrun: {name: t}\ndomain: {kind: tabletop, blocks: 3, problems: 2}\n"
                      "tabletop: {length: 9.0, clutter: [0.0, 0.3], strategies: ['grid(4)', 'lazy(20)']}\n")
    folder = run_training(config, [], out=tmp_path, ctx=JobContext(serial=True, progress=False))
    summary = json.loads((folder / "summary.json").read_text())
    rows = read_rows(folder / "metrics.csv")
    assert len(rows) == summary["problems"] == 4 and [r["clutter"] for r in rows] == [0.0, 0.0, 0.3, 0.3]
    for name in ("grid_4", "lazy_20"):
        assert summary[f"{name}_solved"] == sum(r[f"{name}_solved"] for r in rows)
        assert summary[f"{name}_solved"] == summary[f"clutter0_{name}_solved"] + summary[f"clutter30_{name}_solved"]
        assert all(r[f"{name}_length"] >= r["optimal_cost"] for r in rows if r[f"{name}_solved"])
    assert (folder / "tabletop.png").is_file()
    config.write_text("job: search\nrun: {name: u}\ndomain: {kind: tabletop}\nsearch: {planners: [bfs]}\n")
    with pytest.raises(ConfigError, match=r"section 'search'.*domain.kind: blocks"):
        run_training(config, [], out=tmp_path, ctx=JobContext(serial=True, progress=False))
    config.write_text("job: search\nrun: {name: v}\ntabletop: {length: 9.0}\n")
    with pytest.raises(ConfigError, match=r"section 'tabletop'.*domain.kind: tabletop"):
        run_training(config, [], out=tmp_path, ctx=JobContext(serial=True, progress=False))
