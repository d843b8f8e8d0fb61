"""Outcome distributions of every PPDDL effect form, against distributions computed by hand."""

from __future__ import annotations

import pytest

from common.grounding import ground
from common.ppddl import load

DOMAIN = """
(define (domain forms)
  (:requirements :typing :negative-preconditions :conditional-effects :probabilistic-effects)
  (:types thing)
  (:predicates (a) (b) (c) (p ?x - thing) (q ?x - thing))
  (:action act :parameters () :precondition (and) :effect {effect})
  (:action toggle-c :parameters () :effect (and (when (c) (not (c))) (when (not (c)) (c)))))
(define (problem forms-1)
  (:domain forms)
  (:objects x1 x2 x3 - thing)
  (:init {init})
  (:goal (a)))
"""


def distribution(write_pddl, effect: str, init: str = "") -> dict[frozenset[str], float]:
    """{atoms true after the action: probability} for the one action, from the initial state."""
    task = ground(load([write_pddl("forms.pddl", DOMAIN.format(effect=effect, init=init))]))
    (action,) = [a.index for a in task.actions if a.schema == "act"]
    transition = task.transition(action, task.init)
    result: dict[frozenset[str], float] = {}
    for probability, state in transition.successors:
        key = frozenset(task.atoms_of(state))
        result[key] = result.get(key, 0.0) + probability
    return result


def expect(expected: dict[tuple[str, ...], float]) -> dict[frozenset[str], float]:
    return {frozenset(f"({atom})" for atom in atoms): p for atoms, p in expected.items()}


def assert_distribution(actual, expected):
    assert set(actual) == set(expected)
    for key, p in expected.items():
        assert actual[key] == pytest.approx(p, abs=1e-12), sorted(key)


def test_probabilistic_remainder_is_nothing_happens(write_pddl):
    actual = distribution(write_pddl, "(probabilistic 0.3 (a))")
    assert_distribution(actual, expect({("a",): 0.3, (): 0.7}))


def test_rational_probabilities(write_pddl):
    actual = distribution(write_pddl, "(probabilistic 2/5 (a) 1/5 (b))")
    assert_distribution(actual, expect({("a",): 0.4, ("b",): 0.2, (): 0.4}))


def test_independent_probabilistic_parts_multiply(write_pddl):
    actual = distribution(write_pddl, "(and (probabilistic 0.5 (a)) (probabilistic 0.4 (b)))")
    assert_distribution(actual, expect({("a", "b"): 0.2, ("a",): 0.3, ("b",): 0.2, (): 0.3}))


def test_nested_probabilistic_inside_a_branch(write_pddl):
    actual = distribution(write_pddl, "(probabilistic 0.5 (and (a) (probabilistic 0.4 (b))))")
    assert_distribution(actual, expect({("a", "b"): 0.2, ("a",): 0.3, (): 0.5}))


def test_when_inside_probabilistic_condition_true(write_pddl):
    actual = distribution(write_pddl, "(probabilistic 0.6 (when (c) (a)) 0.4 (b))", init="(c)")
    assert_distribution(actual, expect({("a", "c"): 0.6, ("b", "c"): 0.4}))


def test_when_inside_probabilistic_condition_false(write_pddl):
    actual = distribution(write_pddl, "(probabilistic 0.6 (when (c) (a)) 0.4 (b))")
    assert_distribution(actual, expect({(): 0.6, ("b",): 0.4}))


def test_probabilistic_inside_when(write_pddl):
    effect = "(when (c) (probabilistic 0.25 (a) 0.25 (and (b) (not (c)))))"
    assert_distribution(distribution(write_pddl, effect, init="(c)"),
                        expect({("a", "c"): 0.25, ("b",): 0.25, ("c",): 0.5}))
    assert_distribution(distribution(write_pddl, effect), expect({(): 1.0}))


def test_mixed_plain_and_conditional_effects_in_one_outcome(write_pddl):
    """The form a public PPDDL library mis-normalises (counts one outcome twice)."""
    effect = "(probabilistic 0.6 (and (a) (when (c) (b))) 0.4 (and (b) (when (c) (not (c)))))"
    assert_distribution(distribution(write_pddl, effect, init="(c)"),
                        expect({("a", "b", "c"): 0.6, ("b",): 0.4}))


def test_forall_effect_with_conditions(write_pddl):
    effect = "(forall (?x - thing) (when (p ?x) (and (q ?x) (not (p ?x)))))"
    actual = distribution(write_pddl, effect, init="(p x1) (p x3)")
    assert_distribution(actual, expect({("q x1", "q x3"): 1.0}))


def test_forall_of_probabilistic_effects_is_a_product(write_pddl):
    actual = distribution(write_pddl, "(forall (?x - thing) (probabilistic 0.5 (q ?x)))")
    assert len(actual) == 8
    assert all(p == pytest.approx(0.125) for p in actual.values())


def test_add_wins_over_delete_in_one_outcome(write_pddl):
    assert_distribution(distribution(write_pddl, "(and (not (a)) (a))"), expect({("a",): 1.0}))


def test_conditions_read_the_state_before_the_action(write_pddl):
    """A swap: both conditions are evaluated before either change happens."""
    effect = "(and (when (a) (and (not (a)) (b))) (when (b) (and (not (b)) (a))))"
    assert_distribution(distribution(write_pddl, effect, init="(a)"), expect({("b",): 1.0}))
    assert_distribution(distribution(write_pddl, effect, init="(a) (b)"), expect({("a", "b"): 1.0}))


def test_equal_outcomes_merge(write_pddl):
    assert_distribution(distribution(write_pddl, "(probabilistic 0.5 (a) 0.3 (a))"),
                        expect({("a",): 0.8, (): 0.2}))


def test_expected_cost_of_probabilistic_costs(write_pddl):
    domain = DOMAIN.replace(":probabilistic-effects)", ":probabilistic-effects :action-costs)")
    effect = "(and (increase (total-cost) 1) (probabilistic 0.25 (and (a) (increase (total-cost) 4))))"
    path = write_pddl("costs.pddl", domain.format(effect=effect, init=""))
    task = ground(load([path]))
    transition = task.transition(0, task.init)
    assert task.uses_costs
    assert transition.cost == pytest.approx(1 + 0.25 * 4)


def test_a_conditional_effect_is_recomputed_for_states_that_differ_in_its_condition(write_pddl):
    """Outcomes are cached per the atoms the effect's conditions read, disjunctions included:
    after asking in a state where ``(and (a) (or (b) (c)))`` holds, a state where it does not
    must get its own answer (by hand: where it holds, ``(a)`` is cleared; with ``(a)`` alone
    nothing happens; the second part only makes ``(b)`` a fluent)."""
    effect = "(and (when (and (a) (or (b) (c))) (not (a))) (when (not (a)) (b)))"
    task = ground(load([write_pddl("forms.pddl", DOMAIN.format(effect=effect, init="(a) (b)"))]))
    (action,) = [a.index for a in task.actions if a.schema == "act"]

    def after(atoms: list[str]) -> set[frozenset[str]]:
        state = task.state_from_atoms(atoms)
        return {frozenset(task.atoms_of(n)) for _, n in task.transition(action, state).successors}

    assert after(["(a)", "(b)"]) == {frozenset({"(b)"})}
    assert after(["(a)"]) == {frozenset({"(a)"})}
    assert after(["(a)", "(c)"]) == {frozenset({"(c)"})}


COSTED_FORMS = """
(define (domain costs)
  (:requirements :probabilistic-effects :action-costs)
  (:predicates (a) (b))
  (:functions (total-cost))
  (:action act :parameters () :effect
    (probabilistic 0.5 (and (a) (increase (total-cost) 2))
                   0.25 (and (a) (increase (total-cost) 4))
                   0.25 (and (b) (increase (total-cost) 8)))))
(define (problem costs-1) (:domain costs) (:init) (:goal (a)))
"""


def test_outcomes_with_the_same_change_merge_with_their_mean_cost(write_pddl):
    """Two branches add (a), at costs 2 and 4 with probabilities 0.5 and 0.25: one outcome of
    probability 0.75 and cost (0.5 * 2 + 0.25 * 4) / 0.75 = 8/3; (b) at 8 stays apart. The
    action's expected cost is 0.75 * 8/3 + 0.25 * 8 = 4."""
    task = ground(load([write_pddl("costs.pddl", COSTED_FORMS)]))
    (action,) = [a.index for a in task.actions if a.schema == "act"]
    outcomes = {frozenset(task.atoms_of(o.add)): (o.probability, o.cost)
                for o in task.outcomes(action, task.init)}
    assert outcomes == {frozenset({"(a)"}): (pytest.approx(0.75), pytest.approx(8 / 3)),
                        frozenset({"(b)"}): (pytest.approx(0.25), pytest.approx(8.0))}
    assert task.transition(action, task.init).cost == pytest.approx(4.0)


def test_two_branches_with_one_change_merge_too(write_pddl):
    """As above with two branches only (0.5 at cost 2, 0.5 at cost 4, both adding (a)): one
    outcome of probability 1 and cost 3."""
    text = COSTED_FORMS.replace(
        """(probabilistic 0.5 (and (a) (increase (total-cost) 2))
                   0.25 (and (a) (increase (total-cost) 4))
                   0.25 (and (b) (increase (total-cost) 8)))""",
        """(probabilistic 0.5 (and (a) (increase (total-cost) 2))
                   0.5 (and (a) (increase (total-cost) 4)))""")
    task = ground(load([write_pddl("costs2.pddl", text)]))
    (action,) = [a.index for a in task.actions if a.schema == "act"]
    (outcome,) = task.outcomes(action, task.init)
    assert (outcome.probability, outcome.cost) == (pytest.approx(1.0), pytest.approx(3.0))


FORALL = """
(define (domain every)
  (:requirements :typing :universal-preconditions)
  (:types thing)
  (:predicates (p ?x - thing) (done))
  (:action mark :parameters (?x - thing) :effect (p ?x))
  (:action finish :parameters () :precondition (forall (?x - thing) (p ?x)) :effect (done)))
(define (problem every-1) (:domain every) (:objects x1 x2 x3 - thing) (:init) (:goal (done)))
"""


def test_a_universal_precondition_needs_every_object(write_pddl):
    """finish needs (p x) for x1, x2 and x3: applicable with all three, not with two."""
    task = ground(load([write_pddl("every.pddl", FORALL)]))
    (finish,) = [a.index for a in task.actions if a.schema == "finish"]
    assert finish in task.applicable(task.state_from_atoms(["(p x1)", "(p x2)", "(p x3)"]))
    for two in (["(p x1)", "(p x2)"], ["(p x2)", "(p x3)"], ["(p x1)", "(p x3)"]):
        assert finish not in task.applicable(task.state_from_atoms(two))


FORALL_MIXED = """
(define (domain every)
  (:requirements :typing :universal-preconditions :disjunctive-preconditions)
  (:types thing)
  (:predicates (p ?x - thing) (q ?x - thing) (r ?x - thing) (done))
  (:action mark :parameters (?x - thing) :effect (and (p ?x) (q ?x) (r ?x)))
  (:action finish :parameters ()
    :precondition (forall (?x - thing) (and (p ?x) (or (q ?x) (r ?x)))) :effect (done)))
(define (problem every-1) (:domain every) (:objects x1 x2 x3 - thing) (:init) (:goal (done)))
"""


def test_a_universal_precondition_of_atoms_and_disjunctions_needs_both_for_every_object(
        write_pddl):
    """finish needs, for each of x1..x3, (p x) and one of (q x), (r x): not without the p
    atoms, not without one disjunction."""
    task = ground(load([write_pddl("every2.pddl", FORALL_MIXED)]))
    (finish,) = [a.index for a in task.actions if a.schema == "finish"]
    every = ["(p x1)", "(p x2)", "(p x3)", "(q x1)", "(r x2)", "(q x3)"]
    assert finish in task.applicable(task.state_from_atoms(every))
    assert finish not in task.applicable(task.state_from_atoms(every[3:]))  # no p
    assert finish not in task.applicable(task.state_from_atoms(every[:5]))  # x3 has neither
