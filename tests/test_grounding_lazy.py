"""Effect-only parameters grounded lazily give the same task as grounding them eagerly.

A parameter that occurs only in the atoms of an effect (rectangle-tireworld's teleport target) is
expanded on demand (see ``common.grounding``). These tests ground the same files both ways
(``lazy=False`` is the plain eager grounding) and compare what a solver sees: the applicable
actions by name and their costs and successor distributions in every reachable state, h-max, and
the solved values against the independent value iteration.
"""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.grounding import GroundTask, ground
from common.ppddl import load
from coordinator.ssp import solve
from coordinator.ssp.heuristics import INFINITY, HMax
from tests.conftest import shared_path
from tests.reference_vi import reference_values

BUDGET_S = 60.0
"""Seconds any one solve here may take (each takes far less): a solver that loops fails."""

RECTANGLE = "ippc2008/rectangle-tireworld"

# Effect-only parameters: ``jump``'s ``?to``, ``scatter``'s ``?k`` and ``?d`` (in a forall body), and
# ``shadow``'s ``?x`` (which a forall rebinds inside). Not effect-only: ``mark``'s ``?d``, in a when
# condition.
JUMPS = """
(define (domain jumps)
  (:requirements :typing :negative-preconditions :conditional-effects :probabilistic-effects :action-costs)
  (:types cell colour)
  (:predicates (at ?c - cell) (painted ?c - cell ?k - colour) (lit ?c - cell) (broken))
  (:functions (total-cost) - number)
  (:action jump
    :parameters (?from ?to - cell)
    :precondition (and (at ?from) (not (broken)))
    :effect (and (not (at ?from)) (increase (total-cost) 2)
                 (probabilistic 0.7 (at ?to) 0.2 (and (at ?to) (broken)))))
  (:action scatter
    :parameters (?c - cell ?k - colour ?d - cell)
    :precondition (at ?c)
    :effect (and (when (lit ?c) (painted ?c ?k)) (increase (total-cost) 1)
                 (forall (?e - cell) (when (at ?e) (probabilistic 0.5 (lit ?d))))))
  (:action mark
    :parameters (?c ?d - cell)
    :precondition (at ?c)
    :effect (and (when (lit ?d) (lit ?c)) (increase (total-cost) 1)))
  (:action shadow
    :parameters (?x - cell)
    :precondition (broken)
    :effect (and (lit ?x) (forall (?x - cell) (not (lit ?x))) (increase (total-cost) 3)))
  (:action repair
    :parameters (?c - cell)
    :precondition (and (broken) (at ?c))
    :effect (and (not (broken)) (increase (total-cost) 4))))
(define (problem jumps-1)
  (:domain jumps)
  (:objects c1 c2 c3 - cell red blue - colour)
  (:init (at c1))
  (:goal (and (painted c3 blue) (not (broken)))))
"""


def reachable(task: GroundTask, limit: int = 5_000) -> list[int]:
    """Every state reachable from the initial state (goal states not absorbing), breadth first."""
    seen, frontier = {task.init}, [task.init]
    while frontier:
        nxt = []
        for state in frontier:
            for t in task.transitions(state):
                for _, successor in t.successors:
                    if successor not in seen:
                        seen.add(successor)
                        nxt.append(successor)
        frontier = nxt
        assert len(seen) <= limit, "too many states for this test"
    return sorted(seen)


def observed(task: GroundTask, state: int) -> dict[str, tuple[float, dict[int, float]]]:
    """{action name: (cost, {successor: probability})} over the actions applicable in ``state``."""
    result = {}
    for a in task.applicable(state):
        t = task.transition(a, state)
        result[task.actions[a].name] = (t.cost, {s: p for p, s in t.successors})
    return result


def assert_same_task(lazy: GroundTask, eager: GroundTask) -> list[int]:
    """The two groundings agree on atoms, action count and every reachable state; returns the states."""
    assert lazy.atoms == eager.atoms and lazy.init == eager.init
    assert len(lazy.actions) == len(eager.actions)
    assert not eager.actions.families
    states = reachable(eager)
    assert reachable(lazy) == states
    for state in states:
        assert observed(lazy, state) == observed(eager, state), lazy.atoms_of(state)
    return states


def assert_same_hmax(lazy: GroundTask, eager: GroundTask, states: list[int]) -> None:
    lazy_h, eager_h = HMax(lazy), HMax(eager)
    for state in states:
        assert lazy_h(state) == eager_h(state), lazy.atoms_of(state)
        assert lazy_h.steps(state) == eager_h.steps(state), lazy.atoms_of(state)


def test_jumps_lazy_and_eager_grounding_agree(write_pddl):
    path = write_pddl("jumps.pddl", JUMPS)
    lazy, eager = ground(load([path])), ground(load([path]), lazy=False)
    families = {f.schema.action.name: f.schema.free for f in lazy.actions.families}
    assert families == {"jump": ("?to",), "scatter": ("?k", "?d"), "shadow": ("?x",)}
    assert {a.schema for a in lazy.actions.eager} == {"mark", "repair"}
    states = assert_same_task(lazy, eager)
    assert len(states) > 20
    assert_same_hmax(lazy, eager, states)


def test_every_lazy_action_is_found_by_its_name_and_index(write_pddl):
    task = ground(load([write_pddl("jumps.pddl", JUMPS)]))
    names = [action.name for action in task.actions]
    assert len(set(names)) == len(names) == len(task.actions)
    for index, action in enumerate(task.actions):
        assert action.index == index
        assert task.actions[index] == action
        assert task.action_by_name(action.name).index == index
    assert task.actions[-1] == task.actions[len(task.actions) - 1]
    assert [a.index for a in task.actions[2:5]] == [2, 3, 4]
    assert task.action_by_name("(JUMP c2 c3)").args == ("c2", "c3")
    with pytest.raises(ValueError, match="no applicable-in-principle"):
        task.action_by_name("(jump c2 red)")
    with pytest.raises(IndexError):
        task.actions[len(task.actions)]


def test_effect_only_parameter_of_an_empty_type_gives_no_action(write_pddl):
    text = JUMPS.replace("(:objects c1 c2 c3 - cell red blue - colour)", "(:objects c1 c2 c3 - cell)")
    text = text.replace("(painted c3 blue)", "(lit c3)")
    path = write_pddl("jumps.pddl", text)
    lazy, eager = ground(load([path])), ground(load([path]), lazy=False)
    assert "scatter" not in {a.schema for a in lazy.actions}
    assert_same_task(lazy, eager)


@pytest.mark.parametrize("problem", ["p01-x5-y5-h2-v2-u0-s1", "p02-x5-y5-h2-v3-u15-s2", "p03-x7-y7-h4-v3-u0-s3"])
def test_rectangle_tireworld_lazy_grounding_matches_eager_and_value_iteration(problem):
    """The IPPC goal does not say (not (dead)): a dead robot teleports to the goal, and the values
    count on it."""
    root = shared_path("ppddl", *RECTANGLE.split("/"))
    parsed = load([root / "domain.pddl", root / f"{problem}.pddl"])
    lazy, eager = ground(parsed), ground(parsed, lazy=False)
    assert [f.schema.action.name for f in lazy.actions.families][:1] == ["ghostteleport"]
    states = assert_same_task(lazy, eager)
    assert_same_hmax(lazy, eager, states)
    result = solve(lazy, max_time=BUDGET_S)
    probability, cost = reference_values(lazy)
    assert result.goal_probability == pytest.approx(probability, abs=1e-6)
    assert result.expected_cost == pytest.approx(cost, rel=1e-6, abs=1e-6)
    assert (result.goal_probability, result.expected_cost) == pytest.approx(
        (solve(eager, max_time=BUDGET_S).goal_probability,
         solve(eager, max_time=BUDGET_S).expected_cost))


def _rectangle_p15() -> GroundTask:
    root = shared_path("ppddl", *RECTANGLE.split("/"))
    return ground(load([root / "domain.pddl", root / "p15-x60-y60-h15-v25-u1500-s15.pddl"]))


def test_rectangle_tireworld_p15_grounds_its_13_million_teleports_as_families():
    task = _rectangle_p15()
    assert len(task.actions.families) == 60 * 60
    assert len(task.actions) == len(task.actions.eager) + 60 ** 4
    dead = task.with_facts(task.init, ["(dead)"])
    teleports = [a for a in task.applicable(dead) if task.actions[a].schema == "ghostteleport"]
    assert len(teleports) == 60 * 60
    to_goal = task.action_by_name("(ghostteleport n0 n0 n59 n59)").index
    assert to_goal in teleports
    (successor,) = task.transition(to_goal, dead).successors
    assert task.is_goal(successor[1])
    assert not any(task.actions[a].schema == "ghostteleport" for a in task.applicable(task.init))


@pytest.mark.slow
def test_rectangle_tireworld_p15_solves_by_dying_and_teleporting():
    """The start cell is unsafe: any move kills, then a teleport reaches the goal. h-max says two
    actions at least, so that is optimal."""
    task = _rectangle_p15()
    assert HMax(task)(task.init) == 2.0
    result = solve(task, max_time=BUDGET_S)
    assert (result.goal_probability, result.expected_cost) == pytest.approx((1.0, 2.0))


# --------------------------------------------------------------------------- random domains
CELL_ATOMS = ["(p ?x)", "(q ?x)", "(p ?y)", "(q ?y)"]
ATOMS_0 = ["(a)", "(b)"]


@st.composite
def effects(draw, depth=0, forall=False):
    """A random effect over (a), (b), (p _), (q _) whose atoms may mention ?y (then often effect-only)."""
    kinds = ["lit", "and", "when", "prob", "forall"] if depth < 2 else ["lit"]
    kind = draw(st.sampled_from(kinds))
    if kind == "lit":
        atom = draw(st.sampled_from(ATOMS_0 + CELL_ATOMS + (["(p ?z)", "(q ?z)"] if forall else [])))
        return atom if draw(st.booleans()) else f"(not {atom})"
    if kind == "and":
        return "(and " + " ".join(draw(st.lists(effects(depth + 1, forall), min_size=1, max_size=3))) + ")"
    if kind == "when":
        atom = draw(st.sampled_from(ATOMS_0 + ["(p ?x)", "(q ?x)"] + (["(p ?z)"] if forall else [])))
        condition = atom if draw(st.booleans()) else f"(not {atom})"
        return f"(when {condition} {draw(effects(depth + 1, forall))})"
    if kind == "forall":
        return f"(forall (?z - cell) {draw(effects(depth + 1, True))})"
    weights = draw(st.lists(st.integers(1, 10), min_size=1, max_size=2))
    total = max(10, sum(weights) + draw(st.integers(0, 3)))
    return "(probabilistic " + " ".join(f"{w}/{total} {draw(effects(depth + 1, forall))}" for w in weights) + ")"


@st.composite
def problems(draw):
    actions = []
    for i in range(draw(st.integers(2, 4))):
        pool = ATOMS_0 + ["(p ?x)", "(q ?x)"] + (["(q ?y)"] if draw(st.booleans()) else [])
        literals = draw(st.lists(st.tuples(st.sampled_from(pool), st.booleans()), max_size=1))
        pre = " ".join(atom if positive else f"(not {atom})" for atom, positive in literals)
        actions.append(f"(:action act{i} :parameters (?x ?y - cell) :precondition (and {pre}) "
                       f":effect {draw(effects())})")
    init = " ".join(draw(st.lists(st.sampled_from(["(a)", "(b)", "(p c1)", "(q c2)"]), unique=True)))
    goal = draw(st.sampled_from(["(q c3)", "(and (a) (p c2))", "(and (not (a)) (q c1))"]))
    return f"""(define (domain random)
  (:requirements :typing :negative-preconditions :conditional-effects :probabilistic-effects)
  (:types cell)
  (:predicates (a) (b) (p ?c - cell) (q ?c - cell))
  {' '.join(actions)})
(define (problem random-1) (:domain random) (:objects c1 c2 c3 - cell) (:init {init}) (:goal {goal}))"""


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=problems())
def test_random_domains_lazy_and_eager_grounding_agree(write_pddl, text):
    path = write_pddl("random.pddl", text)
    lazy, eager = ground(load([path])), ground(load([path]), lazy=False)
    states = assert_same_task(lazy, eager)
    assert_same_hmax(lazy, eager, states)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=problems())
def test_layered_hmax_equals_dijkstra_hmax(write_pddl, text):
    """With unit costs h-max runs in layers; the Dijkstra over atoms is an independent check."""
    task = ground(load([write_pddl("random.pddl", text)]))
    h = HMax(task)
    for state in reachable(task):
        layered = h.steps(state)
        assert layered == (INFINITY if h.unsatisfiable else h._dijkstra(state))
