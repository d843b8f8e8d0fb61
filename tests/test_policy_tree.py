"""Policy trees: unrolling, shared nodes, RTL paths and their probabilities, msgpack."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.grounding import ground
from common.policy_tree import LeafKind, PolicyTree, unroll
from common.ppddl import load
from coordinator.ssp import solve
from domains.examples import DELICATE_CANS
from tests.conftest import shared_path

BUDGET_S = 60.0
"""Seconds any one solve here may take (each takes far less): a solver that loops fails."""


@pytest.fixture(scope="module")
def cans():
    task = ground(load([DELICATE_CANS]))
    return task, solve(task, max_time=BUDGET_S)


def test_unrolled_tree_has_the_policy_goal_probability(cans):
    task, result = cans
    tree = unroll(task, result.action_for, task.init, max_depth=20)
    assert tree.leaf_probability(LeafKind.GOAL) == pytest.approx(result.goal_probability)
    assert tree.leaf_probability(LeafKind.DEAD_END) == pytest.approx(1 - result.goal_probability)
    paths = list(tree.paths())
    assert sum(p.probability for p in paths) == pytest.approx(1.0)
    assert len(paths) == tree.path_count()
    assert {p.leaf for p in paths} == {LeafKind.GOAL, LeafKind.DEAD_END}
    root = tree.nodes[tree.root]
    assert root.action_name.startswith("(pick")


def test_depth_bound_cuts_paths_off(cans):
    task, result = cans
    tree = unroll(task, result.action_for, task.init, max_depth=2)
    kinds = {p.leaf for p in tree.paths()}
    assert kinds == {LeafKind.CUTOFF}
    assert all(len(p.nodes) == 3 for p in tree.paths())


def test_equal_nodes_are_shared_so_the_dag_stays_small():
    """Triangle-tireworld p02: many paths meet in the same (state, depth) nodes."""
    folder = shared_path("ppddl", "ippc2008", "triangle-tireworld")
    task = ground(load([folder / "domain.pddl", folder / "p02.pddl"]))
    result = solve(task, max_time=BUDGET_S)
    tree = unroll(task, result.action_for, task.init, max_depth=40)
    path_nodes = sum(len(p.nodes) for p in tree.paths())
    assert len(tree.nodes) < path_nodes / 5
    assert tree.leaf_probability(LeafKind.GOAL) == pytest.approx(1.0)


def test_horizon_policy_unrolls_with_steps_left(cans):
    task, _ = cans
    result = solve(task, horizon=6, max_time=BUDGET_S)
    tree = unroll(task, result.action_for, task.init, max_depth=50, horizon=6)
    assert tree.leaf_probability(LeafKind.GOAL) == pytest.approx(result.goal_probability)
    assert max(len(p.nodes) for p in tree.paths()) <= 7


def test_msgpack_round_trip(cans):
    task, result = cans
    tree = unroll(task, result.action_for, task.init, max_depth=20)
    again = PolicyTree.from_msgpack(tree.to_msgpack())
    assert again == tree
    assert again.state_atoms(again.root) == task.atoms_of(task.init)


def test_msgpack_of_another_format_is_refused():
    import msgpack

    with pytest.raises(ValueError, match="stamp-tree/1"):
        PolicyTree.from_msgpack(msgpack.packb({"format": "other"}))


@settings(max_examples=40, deadline=None)
@given(depth=st.integers(0, 12), start=st.integers(0, 3))
def test_path_probabilities_sum_to_one_from_any_start(cans, depth, start):
    task, result = cans
    state = task.init
    for _ in range(start):  # walk a few steps down the policy first
        action = result.action_for(state)
        if action is None:
            break
        state = task.transition(action, state).successors[-1][1]
    tree = unroll(task, result.action_for, state, max_depth=depth)
    assert sum(p.probability for p in tree.paths()) == pytest.approx(1.0)
    assert tree.path_count() == len(list(tree.paths()))
