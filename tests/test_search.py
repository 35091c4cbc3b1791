"""Classical planning: the blocks world's state count, optimal search, the relaxation heuristics, iterated width and
LRTA*, each against an exact answer (breadth-first distances over the whole reachable graph)."""
from __future__ import annotations

import math
from math import comb, factorial

import pytest

from distirl.config import ConfigError
from distirl.search.graph_search import (
    NoveltyTable,
    astar,
    breadth_first,
    goal_distances,
    greedy_best_first,
    iterative_width,
    iw,
    serialized_iw,
)
from distirl.search.graphplan import graphplan
from distirl.search.heuristics import (
    blind,
    goal_count,
    h_add,
    h_ff,
    h_max,
    relaxed_plan,
    relaxed_planning_graph,
)
from distirl.search.lrta import LRTAConfig, lrta_star
from distirl.search.strips import (
    Operator,
    StripsProblem,
    blocks_world,
    is_valid_plan,
    random_blocks_problems,
    run_plan,
)


def configurations(n: int) -> int:
    """Blocks-world configurations of n labelled blocks (sets of ordered towers): the sum of the Lah numbers
    L(n, k) = C(n - 1, k - 1) n! / k! (OEIS A000262)."""
    return 1 if n == 0 else sum(comb(n - 1, k - 1) * factorial(n) // factorial(k) for k in range(1, n + 1))


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_blocks_world_reaches_every_configuration_and_nothing_else(n):
    # with the hand empty: every configuration; holding one of n blocks: every configuration of the other n - 1
    problem = blocks_world(n, (tuple(range(n)),), tuple((b,) for b in range(n)))
    assert len(goal_distances(problem)) == configurations(n) + n * configurations(n - 1)


def test_breadth_first_finds_the_exact_distance_and_a_valid_plan():
    for problem in random_blocks_problems(5, 6, seed=1):
        found = breadth_first(problem)
        assert is_valid_plan(problem, found.plan)
        assert found.cost == goal_distances(problem)[problem.init]


def test_moving_one_block_takes_two_steps():
    problem = blocks_world(3, ((0, 1), (2,)), ((0,), (1,), (2,)))
    found = breadth_first(problem)
    assert [problem.operators[i].name for i in found.plan] == ["unstack(b,a)", "put-down(b)"]


def small_problems() -> list[StripsProblem]:
    return random_blocks_problems(4, 4, seed=3) + random_blocks_problems(5, 2, seed=4)


def test_h_max_is_admissible_and_below_h_ff_and_h_add_on_every_reachable_state():
    for problem in small_problems():
        exact = goal_distances(problem)
        for state, h_star in exact.items():
            hm = h_max(problem, state)
            assert hm <= h_star
            assert hm <= h_ff(problem, state) and hm <= h_add(problem, state)
            assert blind(problem, state) <= h_star
            assert (hm == 0) == (h_star == 0)


def test_h_max_with_unit_costs_is_the_relaxed_planning_graphs_goal_level():
    for problem in small_problems():
        for state in list(goal_distances(problem))[:60]:
            assert h_max(problem, state) == relaxed_planning_graph(problem, state).goal_level(problem.goal)


def test_relaxed_plan_runs_in_the_relaxation_and_reaches_the_goal():
    for problem in small_problems():
        for state in list(goal_distances(problem))[:60]:
            held = set(state)
            for i in relaxed_plan(problem, state):
                op = problem.operators[i]
                assert op.pre <= held, f"{op.name} runs before its preconditions are added"
                held |= op.add
            assert problem.goal <= held


def test_h_add_counts_a_shared_achiever_twice_and_h_ff_once():
    # one operator adds both goal atoms: h_add = 2, h_ff = h_max = 1, goal count 2
    both = Operator("both", frozenset({0}), frozenset({1, 2}), frozenset())
    problem = StripsProblem(("s", "g1", "g2"), (both,), frozenset({0}), frozenset({1, 2}))
    assert (h_add(problem, problem.init), h_ff(problem, problem.init), h_max(problem, problem.init)) == (2, 1, 1)
    assert goal_count(problem, problem.init) == 2


def test_an_unreachable_goal_is_infinite_for_every_relaxed_heuristic():
    op = Operator("x", frozenset({0}), frozenset({1}), frozenset())
    problem = StripsProblem(("s", "a", "never"), (op,), frozenset({0}), frozenset({2}))
    assert h_max(problem, problem.init) == h_add(problem, problem.init) == h_ff(problem, problem.init) == math.inf
    assert not astar(problem, h_max).solved and not breadth_first(problem).solved


def test_astar_with_h_max_is_optimal_and_expands_fewer_states_than_blind_search():
    for problem in random_blocks_problems(5, 6, seed=5):
        optimum = goal_distances(problem)[problem.init]
        informed, uninformed = astar(problem, h_max), astar(problem, blind)
        assert informed.cost == uninformed.cost == optimum
        assert is_valid_plan(problem, informed.plan)
        assert informed.expanded <= uninformed.expanded


def test_astar_with_the_exact_distance_expands_only_one_optimal_path():
    # the shortest-path value function (what value iteration or LRTA* converges to) is the perfect heuristic
    for problem in random_blocks_problems(5, 4, seed=15):
        exact = goal_distances(problem)
        found = astar(problem, lambda p, s: float(exact.get(s, math.inf)))
        assert found.cost == exact[problem.init] == found.expanded


def test_greedy_best_first_finds_valid_plans_no_shorter_than_the_optimum():
    for problem in random_blocks_problems(5, 6, seed=6):
        found = greedy_best_first(problem, h_ff)
        assert is_valid_plan(problem, found.plan)
        assert found.cost >= goal_distances(problem)[problem.init]


def test_novelty_is_the_smallest_unseen_atom_set():
    table = NoveltyTable(2)
    table.add(frozenset({1, 2}))
    assert table.novelty(frozenset({3})) == 1
    assert table.novelty(frozenset({1, 2})) == 3       # every set up to size 2 was seen
    table.add(frozenset({2, 3}))
    assert table.novelty(frozenset({1, 3})) == 2       # 1 and 3 seen, never together


def test_iw_without_pruning_is_breadth_first_search():
    for problem in random_blocks_problems(3, 4, seed=7):
        unpruned = iw(problem, len(problem.atoms))
        assert unpruned.cost == breadth_first(problem).cost


def test_iw_solves_atomic_goals_optimally_at_their_width():
    """clear, ontable, holding and handempty goals have width 1 in the blocks world and on(x, y) goals width at
    most 2: IW(1) and IW(2) then return optimal plans; IW(1) expands at most one state per atom."""
    for base in random_blocks_problems(5, 2, seed=8):
        for g, name in enumerate(base.atoms):
            problem = base.with_goal(frozenset({g}))
            optimum = breadth_first(problem).cost
            one = iw(problem, 1)
            assert one.expanded <= len(problem.atoms) + 1
            if not name.startswith("on("):
                assert one.cost == optimum, name
            assert iw(problem, 2).cost == optimum, name


def test_iterative_width_reports_the_width_it_needed():
    problem = random_blocks_problems(4, 1, seed=9)[0]
    found = iterative_width(problem, len(problem.atoms))
    assert found.solved and is_valid_plan(problem, found.plan)
    assert found.width is not None
    if found.width > 1:
        assert not iw(problem, found.width - 1).solved


def test_graphplan_with_one_hand_takes_as_many_layers_as_the_optimal_plan_has_steps():
    for problem in random_blocks_problems(5, 6, seed=14):
        found = graphplan(problem)
        assert found.solved and is_valid_plan(problem, found.plan)
        assert all(len(step) == 1 for step in found.steps)            # one hand: no two moves at once
        assert len(found.steps) == found.levels == goal_distances(problem)[problem.init]


def _op(name: str, pre: set[int], add: set[int], delete: set[int] = frozenset()) -> Operator:
    return Operator(name, frozenset(pre), frozenset(add), frozenset(delete))


def test_graphplan_runs_independent_actions_in_one_step_and_interfering_ones_in_two():
    atoms = ("a", "b", "ga", "gb")
    free = StripsProblem(atoms, (_op("x", {0}, {2}), _op("y", {1}, {3})), frozenset({0, 1}), frozenset({2, 3}))
    assert graphplan(free).steps == ((0, 1),)
    assert breadth_first(free).cost == 2
    # x now deletes b, which y needs: y must go first, then x, in two steps
    clash = StripsProblem(atoms, (_op("x", {0}, {2}, {1}), _op("y", {1}, {3})), frozenset({0, 1}),
                          frozenset({2, 3}))
    found = graphplan(clash)
    assert found.steps == ((1,), (0,)) and is_valid_plan(clash, found.plan)


def test_graphplan_proves_a_relaxed_reachable_goal_unsolvable():
    # on(a,b) and on(b,a) together: each atom is reachable and h_max is finite, but they stay mutex for ever
    base = blocks_world(2, ((0,), (1,)), ((0, 1),))
    goal = frozenset(base.atoms.index(a) for a in ("on(a,b)", "on(b,a)"))
    problem = base.with_goal(goal)
    assert h_max(problem, problem.init) < math.inf
    found = graphplan(problem, max_levels=50)
    assert not found.solved and found.levels < 50
    assert not breadth_first(problem).solved


def test_graphplan_detects_goals_mutex_for_ever():
    # two goal atoms, each reachable, and every action making one deletes the other
    atoms = ("s", "g1", "g2")
    ops = (_op("one", {0}, {1}, {2}), _op("two", {0}, {2}, {1}))
    problem = StripsProblem(atoms, ops, frozenset({0}), frozenset({1, 2}))
    found = graphplan(problem, max_levels=30)
    assert not found.solved and found.levels < 30 and found.nogoods == 0


def test_graphplan_stops_on_the_nogood_test_where_no_pair_of_goals_is_mutex():
    # any two of three goal atoms can hold together (one action makes both), never all three: only the
    # levelled-off nogood count can prove it
    atoms = ("s", "g1", "g2", "g3")
    ops = (_op("12", {0}, {1, 2}, {3}), _op("13", {0}, {1, 3}, {2}), _op("23", {0}, {2, 3}, {1}))
    problem = StripsProblem(atoms, ops, frozenset({0}), frozenset({1, 2, 3}))
    found = graphplan(problem, max_levels=30)
    assert not found.solved and found.levels < 30 and found.nogoods > 0
    assert not breadth_first(problem).solved


def test_siw_on_a_single_atom_goal_is_iterative_width():
    base = random_blocks_problems(5, 1, seed=12)[0]
    for g in range(len(base.atoms)):
        problem = base.with_goal(frozenset({g}))
        assert serialized_iw(problem, 2).plan == iterative_width(problem, 2).plan


def test_siw_solves_whole_configurations_one_goal_atom_at_a_time():
    for problem in random_blocks_problems(5, 8, seed=13):
        found = serialized_iw(problem, 3)
        assert found.solved and is_valid_plan(problem, found.plan)
        assert found.cost >= goal_distances(problem)[problem.init]


@pytest.mark.parametrize("heuristic", [h_max, blind])
def test_lrta_converges_to_an_optimal_path_and_keeps_its_heuristic_admissible(heuristic):
    for problem in random_blocks_problems(4, 4, seed=10):
        exact = goal_distances(problem)
        result = lrta_star(problem, heuristic)
        assert result.converged
        assert result.trial_costs[-1] == exact[problem.init]
        assert is_valid_plan(problem, result.plan)
        assert all(v <= exact[s] for s, v in result.h.items())
        assert all(c >= exact[problem.init] for c in result.trial_costs)


def test_lrta_with_one_trial_reports_not_converged_when_it_still_learns():
    problem = random_blocks_problems(5, 1, seed=11)[0]
    result = lrta_star(problem, blind, LRTAConfig(max_trials=1))
    assert result.trials == 1 and not result.converged and result.backups > 0


def test_bad_inputs_name_what_is_wrong():
    with pytest.raises(ConfigError, match="init"):
        blocks_world(3, ((0, 1),), ((0, 1, 2),))
    with pytest.raises(ConfigError, match="cost"):
        Operator("x", frozenset(), frozenset({0}), frozenset(), cost=0.0)
    with pytest.raises(ConfigError, match="at least 2 blocks"):
        random_blocks_problems(1, 1, seed=0)
    with pytest.raises(ConfigError, match="max_trials"):
        LRTAConfig(max_trials=0)
    problem = blocks_world(2, ((0,), (1,)), ((0, 1),))
    stack = [i for i, op in enumerate(problem.operators) if op.name == "stack(b,a)"]
    with pytest.raises(ValueError, match=r"step 0 \(stack\(b,a\)\)"):
        run_plan(problem, stack)


def test_the_search_job_scores_every_planner_against_the_optimum(tmp_path):
    import json

    from distirl.jobs import JobContext
    from distirl.jobs.training import run_training
    from distirl.runs import read_rows

    config = tmp_path / "search.yaml"
    config.write_text("job: search\nrun: {name: s}\ndomain: {blocks: 4, problems: 3}\n"
                      "search: {planners: ['astar(h_max)', 'gbfs(h_ff)', 'iw(1)', 'lrta(blind)']}\n"
                      "atomic: {problems: 1, widths: [2]}\n")
    folder = run_training(config, [], out=tmp_path, ctx=JobContext(serial=True, progress=False))
    summary = json.loads((folder / "summary.json").read_text())
    rows = read_rows(folder / "metrics.csv")
    assert len(rows) == 3
    optima = [r["optimal_cost"] for r in rows]
    assert [r["astar_h_max_cost"] for r in rows] == optima and summary["astar_h_max_optimal"] == 3
    assert [r["lrta_blind_cost"] for r in rows] == optima
    assert all(r["gbfs_h_ff_cost"] >= r["optimal_cost"] for r in rows)
    assert summary["atomic_on_iw2_optimal"] == 1.0 and summary["atomic_on_goals"] == 12
    assert (folder / "planners.png").is_file()


@pytest.mark.parametrize("spec, match", [("astar(h_nope)", "needs a heuristic"), ("iw(0)", "width K >= 1"),
                                         ("iw", "width K >= 1"), ("dijkstra", "unknown planner"),
                                         ("bfs(h_max)", "takes no argument")])
def test_a_bad_planner_spec_names_its_key(spec, match):
    from distirl.jobs.search import PlannersConfig

    with pytest.raises(ConfigError, match=rf"search\.planners\[1\].*{match}"):
        PlannersConfig(planners=("bfs", spec))
