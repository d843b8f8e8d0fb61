"""The DAG's incremental aggregates against a full recomputation from its structure.

:class:`PolicyDag` keeps reach probabilities, path counts and goal sums up to date as nodes are
refined and change kind. The reference here recomputes every total from scratch, bottom-up over
the finished structure (values from the leaves, as the design defines coverage), so a slip in
the incremental bookkeeping (a merge that does not pass its increase on, a kind change that
leaves a stale sum) shows up as a mismatch on some random sequence of operations.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.outcome_match import MatchedOutcome
from common.refinement import ActionConcretization, ActionRef, Effect, OutcomeState, Segment
from coordinator.policy_dag import LEAF_KINDS, OPEN_KINDS, DagNode, PolicyDag
from tests.coordinator.toy import HOME, state_of

LEAF_CHOICES = ("frontier", "frontier", "goal", "dead_end", "cutoff")
"""Kinds a new child gets (frontier twice as often, so that the DAG keeps growing)."""


def open_value(node: DagNode) -> tuple[float, int]:
    """A made-up value of the plan below an open node, fixed for its kind but not across kinds
    (frontier, replanning, failed: 8, 10, 6 letters), as a replan changes it: a value the DAG
    keeps past a kind change shows up as a mismatch."""
    key = node.id + len(node.kind)
    return (key % 5) / 4, 1 + key % 3


def reference(dag: PolicyDag) -> tuple[float, float, int, int]:
    """Coverage, goal probability, refined and total path counts, from the leaves up."""
    memo: dict[int, tuple[float, float, int, int]] = {}
    for node in sorted(dag.nodes, key=lambda n: -n.depth):
        if node.edge is not None:
            parts = [(o.probability, memo[c.id]) for o, c in node.edge.children]
            memo[node.id] = (math.fsum(p * v[0] for p, v in parts),
                             math.fsum(p * v[1] for p, v in parts),
                             sum(v[2] for _, v in parts), sum(v[3] for _, v in parts))
        elif node.kind == "goal":
            memo[node.id] = (1.0, 1.0, 1, 1)
        elif node.kind in LEAF_KINDS:
            memo[node.id] = (0.0, 0.0, 0, 1)
        else:
            assert node.kind in OPEN_KINDS
            probability, count = open_value(node)
            memo[node.id] = (0.0, probability, 0, count)
    return memo[dag.root.id]


def reference_reach(dag: PolicyDag) -> list[float]:
    reach = [0.0] * len(dag.nodes)
    reach[dag.root.id] = 1.0
    for node in sorted(dag.nodes, key=lambda n: n.depth):  # every edge goes one level down
        for outcome, child in node.edge.children if node.edge is not None else ():
            reach[child.id] += reach[node.id] * outcome.probability
    return reach


operation = st.tuples(
    st.sampled_from(["refine", "refine", "refine", "kind"]),
    st.integers(0, 10**6),                                  # which frontier / open node
    st.lists(st.integers(1, 4), min_size=1, max_size=3),    # outcome weights
    st.lists(st.integers(0, 3), min_size=3, max_size=3),    # successor states (few: merges)
    st.lists(st.integers(0, 4), min_size=3, max_size=3),    # kinds of new children
    st.sampled_from(["replanning", "failed", "frontier"]),
)


def _refine(dag: PolicyDag, node: DagNode, weights, successors, kinds, step: int) -> None:
    total = sum(weights)
    names = [f"o{k}" for k in range(len(weights))]
    outcomes = tuple(MatchedOutcome(n, w / total, successors[k])
                     for k, (n, w) in enumerate(zip(names, weights)))
    states = tuple(OutcomeState(n, o.probability, Effect(), state_of([f"(s{o.successor})"]))
                   for n, o in zip(names, outcomes))
    concretization = ActionConcretization(ActionRef("act"), (), (Segment((HOME, HOME)),), states)
    choice = iter(kinds)

    def classify(abstract, depth, steps_left, plan_id):
        return LEAF_CHOICES[next(choice)], 0

    dag.refine(node, concretization, outcomes, f"j{step}", classify)


@settings(max_examples=150, deadline=None)
@given(st.lists(operation, max_size=25))
def test_incremental_totals_equal_a_recomputation(operations):
    dag = PolicyDag(0, state_of([]), None, 0, "frontier", 0)
    for step, (what, pick, weights, successors, kinds, new_kind) in enumerate(operations):
        if what == "refine":
            frontier = sorted(dag.frontier(), key=lambda n: n.id)
            if frontier:
                _refine(dag, frontier[pick % len(frontier)], weights, successors, kinds, step)
        else:
            unrefined = [n for n in dag.nodes if n.kind in OPEN_KINDS]
            if unrefined:
                dag.set_kind(unrefined[pick % len(unrefined)], new_kind)
        totals = dag.totals(open_value)
        coverage, goal, refined_paths, total_paths = reference(dag)
        assert totals.coverage == pytest.approx(coverage, abs=1e-12)
        assert totals.goal_probability == pytest.approx(goal, abs=1e-12)
        assert (totals.refined_paths, totals.total_paths) == (refined_paths, total_paths)
        assert list(totals.reach) == pytest.approx(reference_reach(dag), abs=1e-12)
        assert sorted(n.id for n in dag.frontier()) == [n.id for n in dag.nodes
                                                   if n.kind == "frontier"]


def test_a_merge_passes_its_reach_on_to_the_subtree_below():
    """By hand: root -(1/2)-> a, -(1/2)-> b; a refined first with a goal child g; then b's only
    outcome arrives at a's key (a merge), so a, and g below it, are reached with probability 1."""
    dag = PolicyDag(0, state_of([]), None, 0, "frontier", 0)
    _refine(dag, dag.root, [1, 1], [1, 2, 0], [0, 0, 0], 0)
    a, b = (child for _, child in dag.root.edge.children)
    # a's child: a goal leaf at depth 2; then b's only outcome arrives at the same key
    _refine(dag, a, [1], [3, 0, 0], [2, 0, 0], 1)
    assert dag.totals(open_value).coverage == 0.5
    _refine(dag, b, [1], [3, 0, 0], [0, 0, 0], 2)
    assert dag.merges == 1
    assert dag.totals(open_value).coverage == 1.0
    assert dag.totals(open_value).refined_paths == 2


def test_a_merge_above_a_diamond_passes_its_reach_down_both_sides_once():
    """By hand: root -(1/2)-> a -> x, root -(1/2)-> b; x -(1/2)-> y1, -(1/2)-> y2; each y goes
    on with 1/2 to the same goal z (a merge) and with 1/2 to a frontier of its own. z's reach
    is 1/8 + 1/8. When b's outcome arrives at x's key, x gains 1/2 and z, reached from y1 and
    from y2 in that one pass, gains 1/8 + 1/8 more: coverage 1/2, and the refined paths double
    from 2 to 4."""
    dag = PolicyDag(0, state_of([]), None, 0, "frontier", 0)
    _refine(dag, dag.root, [1, 1], [1, 2, 0], [0, 0, 0], 0)
    a, b = (child for _, child in dag.root.edge.children)
    _refine(dag, a, [1], [3, 0, 0], [0, 0, 0], 1)
    (_, x), = a.edge.children
    _refine(dag, x, [1, 1], [5, 6, 0], [0, 0, 0], 2)
    y1, y2 = (child for _, child in x.edge.children)
    _refine(dag, y1, [1, 1], [7, 8, 0], [2, 0, 0], 3)
    _refine(dag, y2, [1, 1], [7, 9, 0], [0, 0, 0], 4)
    assert dag.merges == 1
    assert dag.totals(open_value).coverage == 0.25
    _refine(dag, b, [1], [3, 0, 0], [0, 0, 0], 5)
    assert dag.merges == 2
    totals = dag.totals(open_value)
    assert totals.coverage == 0.5
    assert totals.refined_paths == 4
    assert list(totals.reach) == pytest.approx(reference_reach(dag), abs=1e-12)
