"""The best ``p / c`` path that the coordinator's dynamic programme finds equals the one plain
enumeration of the policy tree finds, under both cost models; and the loop hands out the path
each model ranks first."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.path_cost import PRODUCT, SUM, cost_model
from coordinator.abstract_model import AbstractModel
from coordinator.plan_eval import MAX_FRONTIER, PlanEvaluator, prune
from coordinator.solve_types import SolveOptions
from tests.coordinator.toy import FakeDispatcher, run
from tests.coordinator.trees import (
    SPLIT,
    Tree,
    best_ratio,
    goal_probability,
    paths,
    policy_paths,
    tree_instance,
)

SIZES = st.sampled_from([1, 2, 3, 10, 12])


def trees(depth: int = 4) -> st.SearchStrategy[Tree]:
    leaf = st.sampled_from(["goal", "goal", "dead"])
    if depth == 0:
        return st.builds(Tree, SIZES, st.lists(st.tuples(st.integers(1, 9), leaf), min_size=1,
                                               max_size=3).map(tuple))
    sub = st.one_of(leaf, trees(depth - 1))
    return st.builds(Tree, SIZES, st.lists(st.tuples(st.integers(1, 9), sub), min_size=1,
                                           max_size=3).map(tuple))


def evaluator(tree: Tree, model) -> tuple[PlanEvaluator, AbstractModel]:
    m = AbstractModel(tree_instance(tree))
    return PlanEvaluator(m, m.solve(m.init, None, max_time=60.0), model), m


def path_ratio(m: AbstractModel, path, model) -> float:
    return (math.prod(s.probability for s in path)
            / model.of(m.domain_size(s.action) for s in path))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tree=trees(), model=st.sampled_from([SUM, PRODUCT]))
def test_best_path_is_the_enumerated_best_ratio(tree, model):
    ev, m = evaluator(tree, model)
    root = ev.evaluate(m.init, None, 64)
    assert root.goal_probability == pytest.approx(goal_probability(tree))
    assert root.paths == policy_paths(tree)
    expected = best_ratio(tree, model)
    assert root.best_ratio == pytest.approx(expected)
    path = ev.best_path(m.init, None, 64)
    if expected == 0.0:
        assert path == []
    else:
        assert m.task.is_goal(path[-1].successor)
        assert path_ratio(m, path, model) == pytest.approx(expected)
        assert ev.largest_frontier() <= MAX_FRONTIER


# SPLIT (tests.coordinator.trees): A 0.9 then four actions of size 10; B 0.1 then one.
# sum: A 0.9 / 41 = 0.022 > B 0.1 / 11 = 0.009; product: A 0.9 / 10^4 < B 0.1 / 10.


@pytest.mark.parametrize("cost, first", [("sum", "o0"), ("product", "o1")])
def test_the_loop_hands_out_the_path_its_cost_model_ranks_first(cost, first):
    instance = tree_instance(SPLIT)
    dispatcher = FakeDispatcher()
    solve, snaps = run(instance, dispatcher, cost=cost)
    assert dispatcher.submitted[0].steps[0].outcome == first
    assert len(dispatcher.submitted[0].steps) == (5 if first == "o0" else 2)
    assert solve.status == "solved" and snaps[-1].coverage == pytest.approx(1.0)


def test_sum_frontier_keeps_a_cheap_path_that_wins_after_an_expensive_action():
    # Below one node: a likely long path (0.9, cost 40) and an unlikely short one (0.1, cost 1).
    # Alone the short one has the best ratio (0.1 > 0.0225); behind an action of size 100 the
    # long one does (0.9 / 140 > 0.1 / 101): the frontier must keep both.
    frontier = prune([(40.0, 0.9, 0, 0), (1.0, 0.1, 1, 0), (50.0, 0.5, 0, 1)], SUM)
    assert [c[:2] for c in frontier] == [(1.0, 0.1), (40.0, 0.9)]
    assert prune([(40.0, 0.9, 0, 0), (1.0, 0.1, 1, 0)], PRODUCT) == ((1.0, 0.1, 1, 0),)


def test_sum_frontier_keeps_only_the_likeliest_of_equal_costs():
    # Three paths of cost 5, the likeliest (0.6) last in the input, the outcome indexes falling
    # as the probability rises: neither the input order nor the index may decide.
    frontier = prune([(5.0, 0.1, 2, 0), (5.0, 0.3, 1, 0), (5.0, 0.6, 0, 0), (9.0, 0.5, 0, 1)],
                     SUM)
    assert frontier == ((5.0, 0.6, 0, 0),)


def test_sum_frontier_is_thinned_to_the_64_best_ratios():
    # 100 undominated paths: cost k, probability k / (k + 1) / 2 for k = 1..100, so the ratio
    # 1 / (2 (k + 1)) falls with k: the 64 best are the 64 cheapest, k = 1..64.
    candidates = [(float(k), k / (k + 1) / 2, 0, k) for k in range(1, 101)]
    frontier = prune(list(reversed(candidates)), SUM)
    assert [c[3] for c in frontier] == list(range(1, 65))
    # Probability k**2 / 10**4 instead: the ratio k / 10**4 rises with k, so the 64 best are
    # the 64 dearest, k = 37..100 (cheapest first, as a frontier is kept).
    candidates = [(float(k), k * k / 1e4, 0, k) for k in range(1, 101)]
    frontier = prune(candidates, SUM)
    assert [c[3] for c in frontier] == list(range(37, 101))


def test_unknown_cost_model_is_named():
    with pytest.raises(ValueError, match="sum, product.*'area'"):
        cost_model("area")
    with pytest.raises(ValueError, match="'area'"):
        SolveOptions(cost="area")


def test_tree_enumeration_counts_every_leaf():
    assert sum(1 for _ in paths(SPLIT)) == 2
    assert goal_probability(SPLIT) == pytest.approx(1.0)


def test_a_node_out_of_steps_or_depth_is_a_cutoff_leaf_not_a_frontier():
    ev, m = evaluator(SPLIT, SUM)
    assert ev.leaf_kind(m.init, None, 5) is None  # the plan acts at the root
    assert ev.leaf_kind(m.init, 0, 5) == "cutoff"  # no steps left
    assert ev.leaf_kind(m.init, None, 0) == "cutoff"  # the depth limit
    assert ev.evaluate(m.init, 0, 5).goal_probability == 0.0
    # Two levels deep: the likely branch (0.9, five actions) is cut off, the unlikely one (0.1,
    # two) reaches the goal: one cut-off leaf and one goal leaf.
    two = ev.evaluate(m.init, None, 2)
    assert (two.paths, two.goal_probability) == (2, pytest.approx(0.1))
    # Five levels hold the likely branch whole: its path is the best under the sum (module
    # docstring's numbers), and following it takes each level's own evaluation.
    assert [s.outcome for s in ev.best_path(m.init, None, 5)] == ["o0"] * 5
    assert [s.outcome for s in ev.best_path(m.init, None, 4)] == ["o1", "o0"]


@pytest.mark.parametrize("tree, target, status, coverage", [
    (Tree(1, ((1, Tree(2, ((1, "goal"),))), (1, "dead"))), 1.0, "solved", 0.5),
    (Tree(1, ((1, "dead"),)), 1.0, "infeasible", 0.0),
    (Tree(1, ((1, "dead"),)), 0.0, "infeasible", 0.0),  # a target of 0 is met, yet nothing is
], ids=["half", "none", "none-target-0"])
def test_a_policy_that_cannot_reach_the_goal_surely_ends_at_its_own_probability(
        tree, target, status, coverage):
    solve, snaps = run(tree_instance(tree), FakeDispatcher(), time_limit=20.0,
                       target_coverage=target)
    assert solve.status == status
    assert snaps[-1].coverage == pytest.approx(coverage)


@pytest.mark.parametrize("horizon, max_depth, coverage", [
    (None, 3, 0.1), (None, 5, 1.0), (4, 64, 0.1), (5, 64, 1.0),
], ids=["depth-3", "depth-5", "horizon-4", "horizon-5"])
def test_the_depth_bound_and_the_horizon_cut_the_policy_where_they_say(horizon, max_depth,
                                                                         coverage):
    """SPLIT reaches the goal after 5 actions on its likely branch (0.9) and after 2 on the
    other (0.1): a depth bound or a horizon of 5 keeps both, one of 3 or 4 the short one only."""
    instance = replace(tree_instance(SPLIT), horizon=horizon)
    solve, snaps = run(instance, FakeDispatcher(), time_limit=20.0, max_depth=max_depth)
    assert solve.status == "solved"
    assert snaps[-1].coverage == pytest.approx(coverage)


def test_a_solve_that_met_its_target_hands_out_no_more_jobs():
    """A target of 0.5 is met by SPLIT's first path (0.9): the solve ends with the other branch
    still a frontier node, and asking it for jobs gives none."""
    solve, snaps = run(tree_instance(SPLIT), FakeDispatcher(), time_limit=20.0,
                       target_coverage=0.5)
    assert solve.status == "partial" and snaps[-1].coverage == pytest.approx(0.9)
    assert any(True for _ in solve.dag.frontier())
    assert solve.jobs(4) == [] and solve.demand(4) == 0


def test_a_random_path_never_follows_an_outcome_that_cannot_reach_the_goal():
    """Half of the root's outcomes are dead ends: every path drawn takes the other half."""
    tree = Tree(1, ((1, "dead"), (1, Tree(2, ((1, "goal"),))), (1, "dead")))
    ev, m = evaluator(tree, SUM)
    drawn = [[s.outcome for s in ev.random_path(m.init, None, 64, random.Random(seed))]
             for seed in range(20)]
    assert drawn == [["o1", "o0"]] * 20


@pytest.mark.parametrize("steps_left, depth_left", [(None, 2), (None, 4), (2, 64), (4, 64)],
                         ids=["depth-2", "depth-4", "steps-2", "steps-4"])
def test_a_random_path_keeps_to_the_depth_and_the_steps_left(steps_left, depth_left):
    """SPLIT within 2 or 4 levels or steps: only the short branch (o1, then the goal: 2
    actions) fits, the long one needs 5, so every path drawn is the short one."""
    ev, m = evaluator(SPLIT, SUM)
    drawn = {tuple(s.outcome for s in ev.random_path(m.init, steps_left, depth_left,
                                                     random.Random(seed)))
             for seed in range(20)}
    assert drawn == {("o1", "o0")}
