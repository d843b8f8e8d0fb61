"""The best ``p / c`` path that the coordinator's dynamic programme finds equals the one plain
enumeration of the policy tree finds, under both cost models; and the loop hands out the path
each model ranks first."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.path_cost import PRODUCT, SUM, cost_model
from coordinator.abstract_model import AbstractModel
from coordinator.plan_eval import MAX_FRONTIER, PlanEvaluator, prune
from coordinator.solve_types import SolveOptions
from tests.coordinator.toy import FakeDispatcher, run
from tests.coordinator.trees import (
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


# root (size 1): A 0.9 -> four actions of size 10 -> goal; B 0.1 -> one action of size 10 -> goal.
# sum: A 0.9 / 41 = 0.022 > B 0.1 / 11 = 0.009; product: A 0.9 / 10^4 < B 0.1 / 10.
CHAIN = Tree(10, ((1, Tree(10, ((1, Tree(10, ((1, Tree(10, ((1, "goal"),))),))),))),))
SPLIT = Tree(1, ((9, CHAIN), (1, Tree(10, ((1, "goal"),)))))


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
