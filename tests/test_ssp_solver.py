"""The SSP solver against published values, an independent reference, and random problems."""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.grounding import ground
from common.ppddl import load
from coordinator.ssp import LAOStar, solve
from domains.examples import DELICATE_CANS
from tests.conftest import shared_path
from tests.reference_vi import reference_values

BUDGET_S = 60.0
"""Seconds any one solve here may take (each takes well under one): a solver that loops fails."""
TRIANGLE = [("p01", 1.0, 6.25), ("p02", 1.0, 11.859375), ("p03", 1.0, 19.217773)]


@pytest.mark.parametrize("problem, probability, cost", TRIANGLE)
def test_triangle_tireworld_matches_published_values(problem, probability, cost):
    folder = shared_path("ppddl", "ippc2008", "triangle-tireworld")
    result = solve(ground(load([folder / "domain.pddl", folder / f"{problem}.pddl"])), max_time=BUDGET_S)
    assert result.goal_probability == pytest.approx(probability, abs=1e-6)
    assert result.expected_cost == pytest.approx(cost, abs=1e-6)


# Small IPPC problems where the reference can enumerate every reachable state. They cover dead
# ends (tireworld, drive), traps (elevators: reversible moves; ex-blocksworld: regions the goal is
# gone from), conditional effects (search-and-rescue, sysAdmin) and rational probabilities.
REFERENCE_CASES = [
    ("ippc2006/tireworld", "p01"), ("ippc2006/drive", "p01"), ("ippc2006/elevators", "p01"),
    ("ippc2006/pitchcatch", "p01"),
    ("ippc2008/search-and-rescue", "p01-z4"), ("ippc2008/sysAdmin-SLP", "p01-n4-l1-s1"),
    ("ippc2008/rectangle-tireworld", "p01-x5-y5-h2-v2-u0-s1"), ("ippc2008/blocksworld", "p01"),
]


@pytest.mark.parametrize("folder, problem", REFERENCE_CASES)
def test_solver_agrees_with_value_iteration_on_ippc_problems(folder, problem):
    root = shared_path("ppddl", *folder.split("/"))
    files = [root / f"{problem}.pddl"]
    if folder != "ippc2006/pitchcatch" and (root / "domain.pddl").exists():
        files.insert(0, root / "domain.pddl")  # pitchcatch problems carry their own domain
    task = ground(load(files))
    result = solve(task, max_time=BUDGET_S)
    probability, cost = reference_values(task)
    assert result.goal_probability == pytest.approx(probability, abs=1e-6)
    assert result.expected_cost == pytest.approx(cost, rel=1e-6, abs=1e-6)
    assert policy_goal_probability(task, result.policy, task.init) == pytest.approx(
        probability, abs=1e-6)


def policy_goal_probability(task, policy, state) -> float:
    """The probability that following ``policy`` (state -> action index) from ``state`` reaches
    the goal: value iteration of that one policy over the states it reaches, from 0 upwards."""
    reached, index = [state], 0
    while index < len(reached):
        here = reached[index]
        index += 1
        if not task.is_goal(here) and here in policy:
            for _, after in task.transition(policy[here], here).successors:
                if after not in reached:
                    reached.append(after)
    value = {s: 1.0 if task.is_goal(s) else 0.0 for s in reached}
    moving = [s for s in reached if not task.is_goal(s) and s in policy]
    for _ in range(100_000):
        change = 0.0
        for s in moving:
            v = sum(p * value[after] for p, after in task.transition(policy[s], s).successors)
            change, value[s] = max(change, v - value[s]), v
        if change < 1e-13:
            break
    return value[state]


SPIN = """
(define (domain spin)
  (:requirements :probabilistic-effects :action-costs :negative-preconditions)
  (:predicates (ready) (done) (lost))
  (:functions (total-cost) - number)
  (:action go :parameters () :precondition (not (ready))
    :effect (and (ready) (increase (total-cost) 1)))
  (:action spin :parameters () :precondition (and (ready) (not (lost)))
    :effect (increase (total-cost) 0))
  (:action risk :parameters () :precondition (and (ready) (not (lost)))
    :effect (and (increase (total-cost) 1) (probabilistic 0.5 (done) 0.5 (lost)))))
(define (problem p) (:domain spin) (:init) (:goal (done)))
"""


def test_a_free_self_loop_is_left_out_and_the_policy_takes_the_exit(write_pddl):
    """Once ready, spinning changes nothing and costs nothing: kept, it would hold (ready)'s
    optimistic P and C up by itself (a trap of one state, whose P only trap elimination
    would bring down to the exit's 0.5) and a policy that spins never reaches the goal. It is
    left out when (ready) is expanded. Derived by hand: P 0.5, cost 1 + 1 = 2, policy go then
    risk."""
    task = ground(load([write_pddl("spin.pddl", SPIN)]))
    solver = LAOStar(task)
    result = solver.solve(task.init, max_time=BUDGET_S)
    assert (result.goal_probability, result.expected_cost) == (0.5, 2.0)
    ready = task.state_from_atoms(["(ready)"])
    node = solver.graph.ids[ready]
    assert sorted(task.actions[a].name for _, _, a in solver.graph.transitions[node]) == [
        "(risk)"]
    assert not solver.traps.collapsed
    assert [task.actions[result.policy[s]].name for s in (task.init, ready)] == ["(go)", "(risk)"]
    assert policy_goal_probability(task, result.policy, task.init) == 0.5


SAFE_SPIN = SPIN.replace("(:action risk", """(:action safe :parameters () :precondition (and (ready) (not (lost)))
    :effect (and (increase (total-cost) 3) (done)))
  (:action risk""")
"""SPIN with a second way out: ``safe`` reaches the goal surely, at cost 3."""


def test_a_trap_with_two_exits_is_left_by_the_surer_one_not_the_cheaper(write_pddl):
    """(ready) is a trap again (spinning is free); its exits are ``risk`` (P 0.5, cost 1) and
    ``safe`` (P 1, cost 3). The better P decides before the cost: by hand P 1, cost 1 + 3 = 4,
    policy go then safe."""
    task = ground(load([write_pddl("safe-spin.pddl", SAFE_SPIN)]))
    result = LAOStar(task).solve(task.init, max_time=BUDGET_S)
    assert (result.goal_probability, result.expected_cost) == (1.0, 4.0)
    ready = task.state_from_atoms(["(ready)"])
    assert [task.actions[result.policy[s]].name for s in (task.init, ready)] == ["(go)", "(safe)"]
    assert policy_goal_probability(task, result.policy, task.init) == 1.0


TWO_DOORS = """
(define (domain doors)
  (:requirements :probabilistic-effects :action-costs :negative-preconditions)
  (:predicates (at-a) (at-b) (done) (lost))
  (:functions (total-cost) - number)
  (:action walk-ab :parameters () :precondition (at-a)
    :effect (and (not (at-a)) (at-b) (increase (total-cost) 5)))
  (:action walk-ba :parameters () :precondition (at-b)
    :effect (and (not (at-b)) (at-a) (increase (total-cost) 5)))
  (:action door-a :parameters () :precondition (at-a)
    :effect (and (not (at-a)) (increase (total-cost) 3) (probabilistic 0.5 (done) 0.5 (lost))))
  (:action door-b :parameters () :precondition (at-b)
    :effect (and (not (at-b)) (increase (total-cost) 1) (probabilistic 0.5 (done) 0.5 (lost)))))
(define (problem doors) (:domain doors) (:init (at-a)) (:goal (done)))
"""


def test_a_trap_left_by_its_greedy_actions_keeps_them(write_pddl):
    """Walking between a and b keeps the optimistic P, so {a, b} is a trap; both doors give
    0.5. From a the cheaper way out is a's own door (3) rather than walking to b's cheaper
    door (5 + 1): the cost backups choose it, and the policy must keep it. By hand: P 0.5,
    cost 3, door-a."""
    task = ground(load([write_pddl("doors.pddl", TWO_DOORS)]))
    solver = LAOStar(task)
    result = solver.solve(task.init, max_time=BUDGET_S)
    assert solver.traps.collapsed
    assert (result.goal_probability, result.expected_cost) == (0.5, 3.0)
    assert task.actions[result.policy[task.init]].name == "(door-a)"


# Too many states for the reference here; values from exact value iteration over all 86,445
# reachable states of p02 (and p01) with another PPDDL front end, agreeing with scikit-decide's LRTDP.
@pytest.mark.parametrize("problem, probability, cost", [("p01", 0.9, 9.2), ("p02", 0.36, 6.08)])
def test_exploding_blocksworld_with_its_traps(problem, probability, cost):
    root = shared_path("ppddl", "ippc2008", "ex-blocksworld")
    result = solve(ground(load([root / "domain.pddl", root / f"{problem}.pddl"])), max_time=BUDGET_S)
    assert result.goal_probability == pytest.approx(probability, abs=1e-6)
    assert result.expected_cost == pytest.approx(cost, abs=1e-6)


def test_policy_attains_its_values_in_simulation():
    """Executing the policy reaches the goal as often, and costs as much, as the solver says."""
    task = ground(load([DELICATE_CANS]))
    result = solve(task, max_time=BUDGET_S)
    rng = random.Random(7)
    runs, goals, total = 4000, 0, 0.0
    for _ in range(runs):
        state = task.init
        while (action := result.action_for(state)) is not None:
            transition = task.transition(action, state)
            total += transition.cost
            state = rng.choices([s for _, s in transition.successors], [p for p, _ in transition.successors])[0]
        goals += task.is_goal(state)
    assert result.goal_probability == pytest.approx(0.7)
    assert goals / runs == pytest.approx(0.7, abs=4 * (0.21 / runs) ** 0.5)
    assert total / runs == pytest.approx(result.expected_cost, rel=0.03)


def test_solves_from_a_mid_tree_state_with_failure_facts_and_reuses_its_tables():
    """The coordinator adds facts such as (obstructs c1 t) and replans from that state."""
    task = ground(load([DELICATE_CANS]), open_predicates=["obstructs"])
    solver = LAOStar(task)
    first = solver.solve(task.init, max_time=BUDGET_S)
    assert (first.goal_probability, first.expected_cost) == pytest.approx((0.7, 5.0))
    blocked = task.with_facts(task.init, ["(obstructs c1 t)", "(obstructs c3 c1)"])
    replanned = solver.solve(blocked, max_time=BUDGET_S)
    assert (replanned.goal_probability, replanned.expected_cost) == pytest.approx((0.7, 9.0))
    assert replanned.goal_probability == pytest.approx(reference_values(task, blocked)[0])
    again = solver.solve(blocked, max_time=BUDGET_S)
    assert again.states_expanded == 0 and again.expected_cost == replanned.expected_cost


def test_facts_of_a_closed_predicate_are_refused_with_their_name():
    task = ground(load([DELICATE_CANS]))
    with pytest.raises(ValueError, match=r"\(obstructs c1 t\)"):
        task.with_facts(task.init, ["(obstructs c1 t)"])


def test_horizon_probability_grows_with_the_horizon():
    task = ground(load([DELICATE_CANS]))
    values = [solve(task, horizon=h, max_time=BUDGET_S).goal_probability for h in range(0, 8)]
    assert values == sorted(values)
    assert values[4] == 0.0 and values[5] == pytest.approx(0.7)  # five actions at least


DETOUR = """
(define (domain detour)
  (:requirements :probabilistic-effects :negative-preconditions)
  (:predicates (start) (ledge) (path-1) (path-2) (top) (fell))
  (:action climb :parameters () :precondition (start)
    :effect (and (not (start)) (ledge)))
  (:action jump :parameters () :precondition (ledge)
    :effect (and (not (ledge)) (probabilistic 0.5 (top) 0.5 (fell))))
  (:action walk :parameters () :precondition (start) :effect (and (not (start)) (path-1)))
  (:action on :parameters () :precondition (path-1) :effect (and (not (path-1)) (path-2)))
  (:action up :parameters () :precondition (path-2) :effect (and (not (path-2)) (top))))
(define (problem detour-1) (:domain detour) (:init (start)) (:goal (top)))
"""


def test_a_finite_horizon_solve_settles_in_one_pass_when_its_greedy_action_switches(write_pddl):
    """The climb looks best (two steps to the top by h-max, the walk three) until the jump is
    expanded: it reaches the top with 0.5 only, so the root switches to the walk, whose path is
    still unexpanded. The pass goes down it at once: the first pass leaves the whole plan
    expanded and exact (walk, on, up: P 1, cost 3), the second changes nothing."""
    task = ground(load([write_pddl("detour.pddl", DETOUR)]))
    result = solve(task, horizon=3, max_time=BUDGET_S)
    assert (result.goal_probability, result.expected_cost) == (1.0, 3.0)
    assert [task.actions[a].name for a in result.policy.values()] == ["(walk)", "(on)", "(up)"]
    assert result.passes == 2
    assert result.states_expanded == 4  # start, ledge, path-1, path-2 (top: goal; fell: dead end)
    assert _finite_horizon_values(task, 3) == (1.0, 3.0)


# --------------------------------------------------------------------------- random problems
ATOMS = ["a", "b", "c", "d"]


@st.composite
def effects(draw, depth=0):
    """A random effect tree over 0-ary atoms: literals, and, when, nested probabilistic."""
    kind = draw(st.sampled_from(["lit", "and", "when", "prob"] if depth < 2 else ["lit"]))
    if kind == "lit":
        atom = draw(st.sampled_from(ATOMS))
        return f"({atom})" if draw(st.booleans()) else f"(not ({atom}))"
    if kind == "and":
        return "(and " + " ".join(draw(st.lists(effects(depth + 1), min_size=1, max_size=3))) + ")"
    if kind == "when":
        atom = draw(st.sampled_from(ATOMS))
        condition = f"({atom})" if draw(st.booleans()) else f"(not ({atom}))"
        return f"(when {condition} {draw(effects(depth + 1))})"
    weights = draw(st.lists(st.integers(1, 10), min_size=1, max_size=3))
    total = max(10, sum(weights) + draw(st.integers(0, 3)))
    branches = " ".join(f"{w}/{total} {draw(effects(depth + 1))}" for w in weights)
    return f"(probabilistic {branches})"


@st.composite
def problems(draw):
    actions = []
    for i in range(draw(st.integers(1, 4))):
        literals = draw(st.lists(st.tuples(st.sampled_from(ATOMS), st.booleans()), max_size=2, unique_by=lambda t: t[0]))
        pre = " ".join(f"({a})" if positive else f"(not ({a}))" for a, positive in literals)
        actions.append(f"(:action act{i} :parameters () :precondition (and {pre}) :effect {draw(effects())})")
    init = " ".join(f"({a})" for a in draw(st.lists(st.sampled_from(ATOMS), unique=True)))
    goal = " ".join(f"({a})" for a in draw(st.lists(st.sampled_from(ATOMS), min_size=1, max_size=2, unique=True)))
    return f"""(define (domain random)
  (:requirements :negative-preconditions :conditional-effects :probabilistic-effects)
  (:predicates {' '.join(f'({a})' for a in ATOMS)})
  {' '.join(actions)})
(define (problem random-1) (:domain random) (:init {init}) (:goal (and {goal})))"""


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=problems(), horizon=st.one_of(st.none(), st.integers(0, 6)))
def test_random_problems_agree_with_brute_force(write_pddl, text, horizon):
    task = ground(load([write_pddl("random.pddl", text)]))
    for action in task.actions:  # every outcome distribution is a distribution
        for state in range(1 << len(task.atoms)):
            if action.precondition.holds(state):
                assert sum(p for p, _ in task.transition(action.index, state).successors) == pytest.approx(1.0)
    result = solve(task, horizon=horizon, max_time=5)
    probability, cost = (_finite_horizon_values(task, horizon) if horizon is not None else reference_values(task))
    assert result.goal_probability == pytest.approx(probability, abs=1e-6)
    assert result.expected_cost == pytest.approx(cost, rel=1e-6, abs=1e-6)
    if horizon is not None:  # acyclic: one pass settles the greedy graph, one confirms it
        assert result.passes <= 2


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=problems(), horizon=st.integers(1, 6), order=st.randoms(use_true_random=False))
def test_one_finite_horizon_solver_reused_from_every_state_agrees_with_brute_force(
        write_pddl, text, horizon, order):
    """A solver keeps what it settled across solves (the coordinator replans from mid-tree
    states with the same one): every later solve, from any state, still gets the exact values."""
    task = ground(load([write_pddl("random.pddl", text)]))
    solver = LAOStar(task, horizon=horizon)
    states = list(range(1 << len(task.atoms)))
    order.shuffle(states)
    for state in states:
        result = solver.solve(state, max_time=5)
        probability, cost = _finite_horizon_values(task, horizon, state)
        assert result.goal_probability == pytest.approx(probability, abs=1e-6)
        assert result.expected_cost == pytest.approx(cost, rel=1e-6, abs=1e-6)
        assert result.passes <= 2


def _finite_horizon_values(task, horizon, state=None):
    """Backward induction over (state, steps left) for the lexicographic objective."""
    from functools import lru_cache

    @lru_cache(maxsize=None)
    def value(state, left):
        if task.is_goal(state):
            return 1.0, 0.0
        if left == 0:
            return 0.0, 0.0
        best = (0.0, 0.0)
        for t in task.transitions(state):
            p = sum(q * value(s, left - 1)[0] for q, s in t.successors)
            c = t.cost + sum(q * value(s, left - 1)[1] for q, s in t.successors)
            if p > best[0] + 1e-9 or (abs(p - best[0]) <= 1e-9 and p > 1e-9 and c < best[1]):
                best = (p, c)
        return best if best[0] > 1e-9 else (0.0, 0.0)

    return value(task.init if state is None else state, horizon)


JUMPS = """
(define (domain jumps)
  (:requirements :typing :negative-preconditions :conditional-effects :probabilistic-effects
                 :action-costs)
  (:types cell colour)
  (:predicates (at ?c - cell) (painted ?c - cell ?k - colour) (lit ?c - cell) (broken))
  (:functions (total-cost) - number)
  (:action jump :parameters (?from ?to - cell) :precondition (and (at ?from) (not (broken)))
    :effect (and (not (at ?from)) (increase (total-cost) 2)
                 (probabilistic 0.7 (at ?to) 0.2 (and (at ?to) (broken)))))
  (:action scatter :parameters (?c - cell ?k - colour ?d - cell) :precondition (at ?c)
    :effect (and (when (lit ?c) (painted ?c ?k)) (increase (total-cost) 1)
                 (forall (?e - cell) (when (at ?e) (probabilistic 0.5 (lit ?d))))))
  (:action mark :parameters (?c ?d - cell) :precondition (at ?c)
    :effect (and (when (lit ?d) (lit ?c)) (increase (total-cost) 1))))
(define (problem jumps-1) (:domain jumps) (:objects c1 c2 c3 - cell red blue - colour)
  (:init (at c1)) (:goal (and (painted c3 blue) (not (broken)))))
"""


def test_values_beyond_a_collapsed_trap_keep_being_backed_up(write_pddl):
    """At (at c1) every action but the jump is a self-loop or climbs a chain of singleton traps
    (lit atoms only ever get added). The greedy action of a collapsed state may be a self-loop
    while its value comes from an exit, so what lies past the exit must keep being backed up:
    it once was not, and the solver never converged (P stuck near 0.9, cost growing). The
    solver now settles this one without collapsing a trap; the bridge ring below is the case
    where one is collapsed and what lies past its exit must be expanded."""
    task = ground(load([write_pddl("jumps.pddl", JUMPS)]))
    result = solve(task, max_time=30)
    probability, cost = reference_values(task)
    assert (probability, cost) == (pytest.approx(0.7), pytest.approx(4.1))
    assert result.goal_probability == pytest.approx(probability, abs=1e-6)
    assert result.expected_cost == pytest.approx(cost, rel=1e-6)
    assert policy_goal_probability(task, result.policy, task.init) == pytest.approx(0.7)


UNREACHABLE = """
(define (domain lamp)
  (:requirements :strips)
  (:predicates (on) (lit) (wired))
  (:action switch :parameters () :precondition (wired) :effect (lit))
  (:action plug :parameters () :precondition (not (on)) :effect (on)))
(define (problem dark) (:domain lamp) (:init) (:goal (lit)))
"""
"""``lit`` needs ``wired``, which no action makes true: out of reach even with deletes
relaxed, so every h-max estimate is infinite and the goal probability 0."""


def test_a_goal_out_of_reach_even_relaxed_has_infinite_h_max_and_probability_zero(write_pddl):
    from coordinator.ssp.heuristics import HMax

    task = ground(load([write_pddl("lamp.pddl", UNREACHABLE)]))
    h = HMax(task)
    assert h.steps(task.init) == math.inf and h(task.init) == math.inf
    result = solve(task, max_time=BUDGET_S)
    assert result.goal_probability == 0.0 and result.states_expanded <= 1
    # The lamp plugged in instead: one action away, at unit cost.
    plugged = ground(load([write_pddl("on.pddl", UNREACHABLE.replace("(:goal (lit))",
                                                                       "(:goal (on))"))]))
    assert HMax(plugged).steps(plugged.init) == 1.0 == HMax(plugged)(plugged.init)


COSTED = """
(define (domain costed)
  (:requirements :strips :action-costs)
  (:predicates (p0) (p1) (g) (q))
  (:functions (total-cost))
  (:action a :parameters () :precondition (p0) :effect (and (p1) (increase (total-cost) 2)))
  (:action b :parameters () :precondition (p1) :effect (and (g) (increase (total-cost) 3)))
  (:action c :parameters () :effect (and (q) (increase (total-cost) 1))))
(define (problem two-goals) (:domain costed) (:init (p0)) (:goal (and (g) (q))))
"""
"""Unequal costs (so h-max runs its Dijkstra): ``g`` costs 2 + 3 by ``a`` then ``b``, ``q``
costs 1 by ``c``; h-max is the larger, 5, in 2 steps; the optimal plan pays all three, 6."""


def test_h_max_with_unequal_costs_is_the_dearest_goal_atom(write_pddl):
    from coordinator.ssp.heuristics import HMax

    task = ground(load([write_pddl("costed.pddl", COSTED)]))
    h = HMax(task)
    assert h(task.init) == 5.0 and h.steps(task.init) == 2.0
    # Two costs only (2 and 3, without c and its goal atom): still 2 + 3, not two steps of one.
    two = ground(load([write_pddl("two.pddl", COSTED.replace(
        "(:action c :parameters () :effect (and (q) (increase (total-cost) 1)))", "").replace(
        "(:goal (and (g) (q)))", "(:goal (g))"))]))
    assert HMax(two)(two.init) == 5.0
    assert h(task.state_from_atoms(["(p1)"])) == 3.0  # g by b alone; q is cheaper
    result = solve(task, max_time=BUDGET_S)
    assert result.goal_probability == 1.0 and result.expected_cost == pytest.approx(6.0)


EITHER = """
(define (domain either)
  (:requirements :strips :action-costs :disjunctive-preconditions)
  (:predicates (aa) (p) (q))
  (:functions (total-cost))
  (:action far :parameters () :effect (and (aa) (increase (total-cost) 10)))
  (:action near :parameters () :effect (and (p) (increase (total-cost) 1)))
  (:action other :parameters () :effect (and (q) (increase (total-cost) 2))))
(define (problem either-one) (:domain either) (:init) (:goal (or (p) (q))))
"""
"""A disjunctive goal, met for 1 by ``near``; ``(aa)``, the first atom, costs 10 and is no
part of the goal."""


def test_h_max_of_a_disjunctive_goal_stays_below_its_cost(write_pddl):
    from coordinator.ssp.heuristics import HMax

    task = ground(load([write_pddl("either.pddl", EITHER)]))
    assert 0.0 <= HMax(task)(task.init) <= 1.0  # admissible: at most the optimal cost
    result = solve(task, max_time=BUDGET_S)
    assert result.goal_probability == 1.0 and result.expected_cost == pytest.approx(1.0)


def test_the_cycle_collector_is_paused_during_a_solve_only(monkeypatch):
    """A solve pauses Python's cycle collector and resumes it after, also when it times out,
    and leaves it paused when the caller had paused it."""
    import gc

    from coordinator.ssp.lao import SolverTimeout

    task = ground(load([DELICATE_CANS]))
    seen = []
    one_pass = LAOStar._pass

    def watched(self, root, deadline):
        seen.append(gc.isenabled())
        return one_pass(self, root, deadline)

    monkeypatch.setattr(LAOStar, "_pass", watched)
    assert gc.isenabled()
    try:
        solve(task, max_time=BUDGET_S)
        assert seen and not any(seen) and gc.isenabled()
        with pytest.raises(SolverTimeout):
            solve(task, max_time=0.0)
        assert gc.isenabled()
        gc.disable()
        solve(task, max_time=BUDGET_S)
        assert not gc.isenabled()
    finally:
        gc.enable()


BRIDGE_RING = """
(define (domain bridge-ring)
  (:requirements :probabilistic-effects :action-costs :negative-preconditions)
  (:predicates (at-a) (at-b) (at-c) (bridge) (done) (lost))
  (:functions (total-cost) - number)
  (:action hop-ab :parameters () :precondition (at-a)
    :effect (and (not (at-a)) (at-b) (increase (total-cost) 0)))
  (:action hop-bc :parameters () :precondition (at-b)
    :effect (and (not (at-b)) (at-c) (increase (total-cost) 0)))
  (:action hop-ca :parameters () :precondition (at-c)
    :effect (and (not (at-c)) (at-a) (increase (total-cost) 0)))
  (:action risk :parameters () :precondition (at-c)
    :effect (and (not (at-c)) (increase (total-cost) 1) (probabilistic 0.5 (bridge) 0.5 (lost))))
  (:action cross :parameters () :precondition (bridge)
    :effect (and (not (bridge)) (increase (total-cost) 1) (probabilistic 0.8 (done) 0.2 (lost)))))
(define (problem bridge-ring) (:domain bridge-ring) (:init (at-a)) (:goal (done)))
"""
"""A free ring a -> b -> c -> a whose one way out, the risk at c, reaches a bridge that still has
to be crossed."""


def test_what_lies_beyond_a_collapsed_rings_exit_is_expanded_and_backed_up(write_pddl):
    """The free ring keeps its optimistic P by itself: it is collapsed, and its members may
    then circle (free, as good by P as the way out), so the bridge beyond the exit is reached
    through the set's exit alone and must still be expanded and backed up. By hand: P 0.5 * 0.8
    = 0.4, cost 1 + 0.5 * 1 = 1.5 from c (the hops are free); the policy walks to c, takes the
    risk and crosses."""
    task = ground(load([write_pddl("bridge-ring.pddl", BRIDGE_RING)]))
    solver = LAOStar(task)
    result = solver.solve(task.init, max_time=BUDGET_S)
    assert solver.traps.collapsed
    assert result.goal_probability == pytest.approx(0.4)
    assert result.expected_cost == pytest.approx(1.5)
    assert policy_goal_probability(task, result.policy, task.init) == pytest.approx(0.4)
    names = {atoms: task.actions[result.policy[task.state_from_atoms([atoms])]].name
             for atoms in ("(at-a)", "(at-b)", "(at-c)", "(bridge)")}
    assert names == {"(at-a)": "(hop-ab)", "(at-b)": "(hop-bc)", "(at-c)": "(risk)",
                     "(bridge)": "(cross)"}


TWINS = """
(define (domain twins)
  (:requirements :probabilistic-effects :action-costs)
  (:predicates (start) (done))
  (:functions (total-cost) - number)
  (:action FIRST :parameters () :precondition (start)
    :effect (and (not (start)) (increase (total-cost) 1) (probabilistic 0.5 (done))))
  (:action SECOND :parameters () :precondition (start)
    :effect (and (not (start)) (increase (total-cost) 1) (probabilistic 0.5 (done)))))
(define (problem twins-1) (:domain twins) (:init (start)) (:goal (done)))
"""


@pytest.mark.parametrize("first, second", [("left", "right"), ("right", "left")])
def test_of_actions_equal_in_p_and_cost_the_policy_takes_the_first_declared(
        write_pddl, first, second):
    """Two actions alike in every way: the solver's choice between equals is the domain's
    order, so the same file always gives the same policy, and swapping them swaps it."""
    text = TWINS.replace("FIRST", first).replace("SECOND", second)
    task = ground(load([write_pddl("twins.pddl", text)]))
    result = solve(task, max_time=BUDGET_S)
    assert (result.goal_probability, result.expected_cost) == (0.5, 1.0)
    assert task.actions[result.policy[task.init]].name == f"({first})"
