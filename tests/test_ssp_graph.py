"""The solver's search graph (dense node ids, flat value lists) and its pass on small hand-made tasks."""

from __future__ import annotations

import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.grounding import ground
from common.ppddl import load
from coordinator.ssp import LAOStar
from coordinator.ssp.graph import SearchGraph
from tests.reference_vi import reachable_states, reference_values
from tests.test_ssp_solver import problems

BUDGET_S = 10.0
"""Seconds any one solve here may take (each takes milliseconds)."""

COIN = """
(define (domain coin)
  (:requirements :probabilistic-effects :negative-preconditions)
  (:predicates (heads) (tails) (stuck))
  (:action flip :parameters () :precondition (not (stuck))
    :effect (probabilistic 1/2 (heads) 1/4 (tails) 1/4 (and (heads) (tails))))
  (:action jam :parameters () :precondition (not (stuck)) :effect (stuck)))
(define (problem toss) (:domain coin) (:init) (:goal (heads)))
"""
"""Flip: heads, tails or both; jam: no action applies afterwards."""


def test_nodes_are_numbered_once_and_transitions_name_successors_by_id(write_pddl):
    task = ground(load([write_pddl("coin.pddl", COIN)]))
    graph = SearchGraph(task, None, "hmax")
    root = graph.node(task.init)
    assert graph.node(task.init) == root == 0 and len(graph) == 1
    assert (graph.P[root], graph.C[root], graph.terminal[root]) == (1.0, 1.0, False)  # h-max 1
    graph.expand(root)
    flip, jam = sorted(graph.transitions[root], key=lambda t: task.actions[t[2]].schema)
    assert flip[0] == jam[0] == 1.0
    by_state = {graph.states[child]: p for p, child in flip[1]}
    heads, tails = task.state_from_atoms(["(heads)"]), task.state_from_atoms(["(tails)"])
    assert by_state == {heads: 0.5, tails: 0.25, heads | tails: 0.25}
    for _, child in flip[1]:
        assert graph.keys[child] == graph.states[child] and graph.ids[graph.keys[child]] == child
        assert graph.goal[child] == task.is_goal(graph.states[child])
        assert graph.terminal[child] == graph.goal[child]  # a goal stops; the others are tips
    (_, stuck), = jam[1]
    assert not graph.terminal[stuck] and graph.P[stuck] == 1.0  # h-max ignores the missing action
    graph.expand(stuck)  # no action applies: a dead end at (0, 0)
    assert graph.transitions[stuck] == () and graph.terminal[stuck]
    assert (graph.P[stuck], graph.C[stuck], graph.best[stuck]) == (0.0, 0.0, -1)
    assert graph.expanded == 2


def test_horizon_nodes_are_state_and_steps_left_pairs(write_pddl):
    task = ground(load([write_pddl("coin.pddl", COIN)]))
    graph = SearchGraph(task, 1, "hmax")
    root = graph.node((task.init, 1))
    graph.expand(root)
    children = {graph.keys[c] for t in graph.transitions[root] for _, c in t[1]}
    assert all(left == 0 for _, left in children)
    for key in children:  # one step used up: goals stay goals, the rest is over
        i = graph.ids[key]
        assert graph.terminal[i] and graph.P[i] == (1.0 if graph.goal[i] else 0.0)


CHAIN = """
(define (domain chain)
  (:requirements :typing)
  (:types cell)
  (:predicates (at ?c - cell) (next ?a ?b - cell))
  (:action step :parameters (?a ?b - cell) :precondition (and (at ?a) (next ?a ?b))
    :effect (and (not (at ?a)) (at ?b))))
(define (problem walk) (:domain chain) (:objects c0 c1 c2 c3 c4 c5 c6 c7 - cell)
  (:init (at c0) (next c0 c1) (next c1 c2) (next c2 c3) (next c3 c4) (next c4 c5) (next c5 c6)
         (next c6 c7))
  (:goal (at c7)))
"""
"""A corridor of seven steps."""


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=problems())
def test_initial_values_are_optimistic(write_pddl, text):
    """Every node starts at a value no worse than its optimum: P 1 unless the goal is out of
    reach (then P 0 is exact), and C at most the optimal cost where the optimal P is 1."""
    task = ground(load([write_pddl("random.pddl", text)]))
    graph = SearchGraph(task, None, "hmax")
    for state in reachable_states(task, task.init):
        i = graph.node(state)
        probability, cost = reference_values(task, state)
        if graph.P[i] == 0.0:
            assert probability == pytest.approx(0.0, abs=1e-9)
        elif probability >= 1.0 - 1e-9:
            assert graph.C[i] <= cost + 1e-9


@given(text=problems())
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_reused_solver_agrees_from_every_reachable_state(write_pddl, text):
    """One solver, many starts (as the coordinator replans): each agrees with value iteration."""
    task = ground(load([write_pddl("random.pddl", text)]))
    solver = LAOStar(task)
    for state in sorted(reachable_states(task, task.init))[:8]:
        result = solver.solve(state, max_time=BUDGET_S)
        assert (result.goal_probability, result.expected_cost) == pytest.approx(
            reference_values(task, state), rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("bad", ["lmcut", ""])
def test_unknown_heuristic_is_refused(write_pddl, bad):
    task = ground(load([write_pddl("coin.pddl", COIN)]))
    with pytest.raises(ValueError, match="unknown heuristic"):
        LAOStar(task, heuristic=bad)


@pytest.mark.parametrize("heuristic", ["hmax", "zero"])
def test_both_heuristics_give_the_same_values(write_pddl, heuristic):
    task = ground(load([write_pddl("chain.pddl", CHAIN)]))
    result = LAOStar(task, heuristic=heuristic).solve(task.init, max_time=BUDGET_S)
    assert (result.goal_probability, result.expected_cost) == (1.0, 7.0)


@given(st.integers(0, 9))
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_horizon_shorter_than_the_corridor_gives_probability_zero(write_pddl, horizon):
    task = ground(load([write_pddl("chain.pddl", CHAIN)]))
    result = LAOStar(task, horizon=horizon).solve(task.init, max_time=BUDGET_S)
    assert result.goal_probability == (1.0 if horizon >= 7 else 0.0)
    assert result.expected_cost == (7.0 if horizon >= 7 else 0.0)


COINS = """
(define (domain chain)
  (:requirements :typing :negative-preconditions :probabilistic-effects)
  (:types coin)
  (:predicates (flipped ?c - coin) (up ?c - coin) (next ?a - coin ?b - coin))
  (:action flip :parameters (?a - coin ?b - coin)
    :precondition (and (flipped ?a) (next ?a ?b) (not (flipped ?b)))
    :effect (and (flipped ?b) (probabilistic 0.5 (up ?b)))))
(define (problem chain-13) (:domain chain)
  (:objects c0 c1 c2 c3 c4 c5 c6 c7 c8 c9 c10 c11 c12 c13 - coin)
  (:init (flipped c0) (next c0 c1) (next c1 c2) (next c2 c3) (next c3 c4) (next c4 c5)
         (next c5 c6) (next c6 c7) (next c7 c8) (next c8 c9) (next c9 c10) (next c10 c11)
         (next c11 c12) (next c12 c13))
  (:goal (flipped c13)))
"""
"""Thirteen coins flipped in order: one action per state, 2**k distinct states after k flips."""


def test_a_pass_looks_at_the_clock_every_time_check_expansions(write_pddl):
    """Under a horizon the first pass expands the whole tree (8,191 states), so a spent budget
    is noticed inside it, at the first clock check: after exactly TIME_CHECK expansions."""
    from coordinator.ssp.lao import TIME_CHECK, SolverTimeout

    task = ground(load([write_pddl("coins.pddl", COINS)]))
    solver = LAOStar(task, horizon=13)
    with pytest.raises(SolverTimeout):
        solver.solve(task.init, max_time=0.0)
    assert solver.expanded == TIME_CHECK == 4096


def test_a_reused_solver_reports_the_states_and_time_of_each_solve(write_pddl):
    task = ground(load([write_pddl("coins.pddl", COINS)]))
    solver = LAOStar(task)
    started = time.perf_counter()
    first = solver.solve(task.init, max_time=BUDGET_S)
    assert 0.0 < first.time_s <= time.perf_counter() - started  # the solve's own clock
    assert first.goal_probability == 1.0 and first.expected_cost == 13.0
    assert first.states_expanded == solver.expanded == 2 ** 13 - 1
    again = solver.solve(task.init, max_time=BUDGET_S)
    assert again.states_expanded == 0 and again.expected_cost == 13.0


RING = """
(define (domain ring)
  (:requirements :probabilistic-effects :action-costs :negative-preconditions)
  (:predicates (at-a) (at-b) (at-c) (done) (lost))
  (:functions (total-cost) - number)
  (:action wait :parameters () :precondition (not (lost)) :effect (increase (total-cost) 0))
  (:action hop-ab :parameters () :precondition (at-a)
    :effect (and (not (at-a)) (at-b) (increase (total-cost) 0)))
  (:action hop-bc :parameters () :precondition (at-b)
    :effect (and (not (at-b)) (at-c) (increase (total-cost) 0)))
  (:action hop-ca :parameters () :precondition (at-c)
    :effect (and (not (at-c)) (at-a) (increase (total-cost) 0)))
  (:action risk :parameters () :precondition (and (at-c) (not (lost)))
    :effect (and (not (at-c)) (increase (total-cost) 1) (probabilistic 0.5 (done) 0.5 (lost)))))
(define (problem ring) (:domain ring) (:init (at-a)) (:goal (done)))
"""
"""Three places on a free ring, a free wait everywhere, and the one way out at c."""


def test_a_trap_of_three_states_is_left_by_walking_to_its_exit(write_pddl):
    """Collapsed as one set, the ring is left by its only exit, the risk at c: c takes it, b
    hops to c and a to b (waiting, free as it is, would stay). c is made first, so its id comes
    first in the set: a policy built in one sweep from c would miss a."""
    from coordinator.ssp.traps import Traps

    task = ground(load([write_pddl("ring.pddl", RING)]))
    graph = SearchGraph(task, None, "hmax")
    places = {p: task.state_from_atoms([f"(at-{p})"]) for p in "abc"}
    ids = {p: graph.node(places[p]) for p in "cab"}
    for i in ids.values():
        graph.expand(i)
    traps = Traps(graph)
    group = frozenset(ids.values())
    traps._collapse(group)
    policy = traps.leaving_policy(group)
    names = {p: task.actions[graph.transitions[ids[p]][policy[ids[p]]][2]].name for p in "abc"}
    assert names == {"a": "(hop-ab)", "b": "(hop-bc)", "c": "(risk)"}


def test_a_state_met_again_with_other_steps_left_is_not_grounded_again(write_pddl):
    """Under a horizon a node is a (state, steps left) pair: the ring's three places come back
    at every step. Their actions and outcomes are worked out once per state; the nodes still
    differ by the steps left (each has its own successors, one step nearer the horizon)."""
    task = ground(load([write_pddl("ring.pddl", RING)]))
    graph = SearchGraph(task, 4, "hmax")
    asked: list[int] = []
    applicable = task.applicable
    task.applicable = lambda state: asked.append(state) or applicable(state)  # type: ignore
    a = task.state_from_atoms(["(at-a)"])
    for left in (4, 3):
        i = graph.node((a, left))
        graph.expand(i)
        hop = next(t for t in graph.transitions[i] if task.actions[t[2]].name == "(hop-ab)")
        assert [graph.keys[child] for _, child in hop[1]] == [
            (task.state_from_atoms(["(at-b)"]), left - 1)]
    assert asked.count(a) == 1


LADDER = """
(define (domain ladder)
  (:requirements :probabilistic-effects :action-costs :negative-preconditions)
  (:predicates (at-a) (at-b) (at-c) (done) (lost))
  (:functions (total-cost) - number)
  (:action climb-slowly :parameters () :precondition (at-a)
    :effect (and (not (at-a)) (at-b) (increase (total-cost) 5)))
  (:action climb :parameters () :precondition (at-a)
    :effect (and (not (at-a)) (at-b) (increase (total-cost) 1)))
  (:action down-ba :parameters () :precondition (at-b)
    :effect (and (not (at-b)) (at-a) (increase (total-cost) 0)))
  (:action up-bc :parameters () :precondition (at-b)
    :effect (and (not (at-b)) (at-c) (increase (total-cost) 1)))
  (:action down-cb :parameters () :precondition (at-c)
    :effect (and (not (at-c)) (at-b) (increase (total-cost) 0)))
  (:action risk :parameters () :precondition (and (at-c) (not (lost)))
    :effect (and (not (at-c)) (increase (total-cost) 0.25) (probabilistic 0.5 (done) 0.5 (lost))))
  (:action leap :parameters () :precondition (and (at-b) (not (lost)))
    :effect (and (not (at-b)) (increase (total-cost) 0.125) (probabilistic 0.2 (done) 0.8 (lost)))))
(define (problem ladder) (:domain ladder) (:init (at-a)) (:goal (done)))
"""
"""A ladder a - b - c, free to climb down; the risk at c (0.5, cost 0.25) and a cheaper leap
at b (0.2, cost 0.125) lead out. Climbing from a has a slow way listed first."""


def _ladder(write_pddl):
    from coordinator.ssp.traps import Traps

    task = ground(load([write_pddl("ladder.pddl", LADDER)]))
    graph = SearchGraph(task, None, "hmax")
    ids = {p: graph.node(task.state_from_atoms([f"(at-{p})"])) for p in "abc"}
    for i in ids.values():
        graph.expand(i)

    def index(place, action):
        names = [task.actions[t[2]].name for t in graph.transitions[ids[place]]]
        return names.index(f"({action})")

    return task, graph, ids, index, Traps(graph)


def test_members_whose_greedy_actions_lead_to_a_leaving_member_keep_them(write_pddl):
    """a climbs (the cheap way) to b, b climbs to c, c takes the risk: only c's action leaves
    the set, but a and b reach it by their own, so all three keep their greedy actions (the
    cost backups chose them); a walk to the exit would take the slow climb, listed first."""
    task, graph, ids, index, traps = _ladder(write_pddl)
    for place, action in (("a", "climb"), ("b", "up-bc"), ("c", "risk")):
        graph.best[ids[place]] = index(place, action)
    group = frozenset(ids.values())
    traps._collapse(group)
    policy = traps.leaving_policy(group)
    assert policy == {ids["a"]: index("a", "climb"), ids["b"]: index("b", "up-bc"),
                      ids["c"]: index("c", "risk")}


def test_a_set_whose_greedy_actions_all_stay_in_it_walks_to_its_surer_exit(write_pddl):
    """Every greedy action stays in the set (a climbs, b and c climb down): the set is left by
    its best exit, the surer risk at c (0.5) rather than the cheaper leap at b (0.2): c
    takes it, b climbs to c, a to b (the first action that gets there, the slow one)."""
    task, graph, ids, index, traps = _ladder(write_pddl)
    for place, action in (("a", "climb"), ("b", "down-ba"), ("c", "down-cb")):
        graph.best[ids[place]] = index(place, action)
    group = frozenset(ids.values())
    traps._collapse(group)
    assert traps.best_exit(group) == (ids["c"], index("c", "risk"))
    assert traps.exit_p(group) == 0.5
    policy = traps.leaving_policy(group)
    assert policy == {ids["a"]: index("a", "climb-slowly"), ids["b"]: index("b", "up-bc"),
                      ids["c"]: index("c", "risk")}


def test_a_set_collapsed_over_part_of_an_earlier_one_absorbs_it(write_pddl):
    """{a, b} collapsed, then {b, c}: b's earlier set joins, all three are one set, and its
    exits are those leaving all three (the risk and the leap), not the climbs between them."""
    task, graph, ids, index, traps = _ladder(write_pddl)
    traps._collapse(frozenset((ids["a"], ids["b"])))
    traps._collapse(frozenset((ids["b"], ids["c"])))
    whole = frozenset(ids.values())
    assert all(traps.collapsed[i] == whole for i in ids.values())
    assert sorted(traps.exits[whole]) == sorted(
        [(ids["b"], index("b", "leap")), (ids["c"], index("c", "risk"))])
