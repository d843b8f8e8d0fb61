"""The abstract side of setting a dining table: PPDDL, named outcomes, problems, the builder.

**The task.** Two plates and two glasses wait on the kitchen counter; each must reach its place
setting on the dining table. The robot carries one item at a time in its hand, or puts items on
the tray and carries the tray. Driving costs 1 per trip; handling an item or the tray costs
:data:`HANDLING_COST`. With more than ``max_safe`` (2) items on it, a carried tray is unsteady:
on the trip each of them falls off with probability ``p_fall`` (0.2) and breaks, and a broken
item can never be set (a dead end).

- ``(drive ?from ?to)``: the hand empty or holding one item;
- ``(carry ?from ?to ?n)``: holding the tray with ``?n`` items on it, at most ``max_safe``;
- ``(carry3 ?from ?to ?a ?b ?c)`` / ``(carry4 ...)``: holding the tray with exactly those items
  on it (in a fixed order, so each set is one action): each falls with ``p_fall``; the outcomes
  are named by what fell, ``ok`` when nothing did, else ``fell_<item>_<item>...``;
- ``(pick ?i ?p)``, ``(put-on-tray ?i ?n ?m)`` (into slot ``?n``, the tray then holding ``?m``),
  ``(take-from-tray ?i ?n ?m)``, ``(set ?i)`` (at its setting on the table),
  ``(pick-tray ?p)``, ``(place-tray ?p)``.

The outcome names are a function of the ground action (the items of a loaded carry are its
arguments), as the refiners' contract asks. The policy an SSP solver finds never carries more
than two items (goal probability 1); a planner for the most likely outcome loads all four, and
reaches the goal with probability 0.8^4 (``bench/``).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from decimal import Decimal
from typing import Any

from common.problem import (
    DomainError,
    Goal,
    GoalCondition,
    NamedProblem,
    Parameter,
    ProblemInstance,
    matching_problem,
    problem_key,
)
from common.refinement import ActionRef, Effect, GroundOutcome
from domains.dining_table.scene import ITEMS, TRAY_SLOTS, dining_scene, jittered_layout, start_state

DOMAIN_NAME = "dining_table"
HANDLING_COST = "0.1"
DIGITS = 12
DOMAIN_SIZES: Mapping[str, int] = {
    "drive": 2, "carry": 2, "carry3": 2, "carry4": 2, "pick": 4, "put-on-tray": 2,
    "take-from-tray": 4, "set": 2, "pick-tray": 4, "place-tray": 2}
COUNTS = tuple(f"n{k}" for k in range(len(TRAY_SLOTS) + 1))

PARAMETERS = (
    Parameter("p_fall", 0.2, "probability that each item on an overloaded tray falls and "
              "breaks on a trip", minimum=0.0, exclusive_maximum=1.0),
    Parameter("max_safe", 2, "items a carried tray holds safely", minimum=1, maximum=3),
    Parameter("jitter", 0.02, "largest shift (m) of the items on the counter, from the seed",
              minimum=0.0, maximum=0.04),
)
PROBLEMS = (
    NamedProblem("dining-table", {}, "two plates and two glasses to their settings; more than "
                 "two items on a carried tray may fall (0.2 each)"),
    NamedProblem("dining-table-steady", {"max_safe": 3},
                 "the tray holds three items safely"),
)


def _decimal(value: float) -> Decimal:
    return Decimal(repr(float(value))).quantize(Decimal(1).scaleb(-DIGITS))


def _loaded_carry(name: str, arity: int, p_fall: Decimal) -> str:
    items = [f"?i{k}" for k in range(arity)]
    order = " ".join(f"(before {a} {b})" for a, b in itertools.pairwise(items))
    on = " ".join(f"(on-tray {i})" for i in items)
    falls = " ".join(f"(probabilistic {p_fall} (and (broken {i}) (not (on-tray {i}))))"
                     for i in items) if p_fall > 0 else ""
    return f"""  (:action {name}
    :parameters (?from ?to - place {" ".join(items)} - item)
    :precondition (and (at ?from) (holding-tray) (tray-count n{arity}) {on} {order}
                       (not (= ?from ?to)))
    :effect (and (not (at ?from)) (at ?to) (increase (total-cost) 1) {falls}))"""


def domain_pddl(p_fall: float, max_safe: int) -> str:
    """The PPDDL domain for the instance's parameters."""
    p = _decimal(p_fall)
    loaded = "\n".join(_loaded_carry(f"carry{k}", k, p)
                       for k in range(max_safe + 1, len(TRAY_SLOTS) + 1))
    return f"""\
; Setting a dining table with a tray that may drop what is piled on it.
(define (domain dining-table)
  (:requirements :typing :negative-preconditions :probabilistic-effects)
  (:types place item count)
  (:constants counter table - place {" ".join(COUNTS)} - count)
  (:predicates (at ?p - place) (on-counter ?i - item) (holding ?i - item) (handempty)
               (holding-tray) (tray-at ?p - place) (on-tray ?i - item) (tray-count ?n - count)
               (next ?n ?m - count) (safe ?n - count) (is-set ?i - item) (broken ?i - item)
               (before ?a ?b - item))
  (:functions (total-cost) - number)
  (:action drive
    :parameters (?from ?to - place)
    :precondition (and (at ?from) (not (holding-tray)) (not (= ?from ?to)))
    :effect (and (not (at ?from)) (at ?to) (increase (total-cost) 1)))
  (:action carry
    :parameters (?from ?to - place ?n - count)
    :precondition (and (at ?from) (holding-tray) (tray-count ?n) (safe ?n)
                       (not (= ?from ?to)))
    :effect (and (not (at ?from)) (at ?to) (increase (total-cost) 1)))
{loaded}
  (:action pick
    :parameters (?i - item ?p - place)
    :precondition (and (at ?p) (handempty) (on-counter ?i) (= ?p counter))
    :effect (and (holding ?i) (not (handempty)) (not (on-counter ?i))
                 (increase (total-cost) {HANDLING_COST})))
  (:action put-on-tray
    :parameters (?i - item ?n ?m - count)
    :precondition (and (holding ?i) (tray-count ?n) (next ?n ?m)
                       (or (and (at counter) (tray-at counter)) (and (at table) (tray-at table))))
    :effect (and (on-tray ?i) (handempty) (not (holding ?i)) (tray-count ?m)
                 (not (tray-count ?n)) (increase (total-cost) {HANDLING_COST})))
  (:action take-from-tray
    :parameters (?i - item ?n ?m - count)
    :precondition (and (handempty) (on-tray ?i) (tray-count ?m) (next ?n ?m)
                       (or (and (at counter) (tray-at counter)) (and (at table) (tray-at table))))
    :effect (and (holding ?i) (not (handempty)) (not (on-tray ?i)) (tray-count ?n)
                 (not (tray-count ?m)) (increase (total-cost) {HANDLING_COST})))
  (:action set
    :parameters (?i - item)
    :precondition (and (holding ?i) (at table) (not (broken ?i)))
    :effect (and (is-set ?i) (handempty) (not (holding ?i))
                 (increase (total-cost) {HANDLING_COST})))
  (:action pick-tray
    :parameters (?p - place)
    :precondition (and (at ?p) (handempty) (tray-at ?p))
    :effect (and (holding-tray) (not (handempty)) (not (tray-at ?p))
                 (increase (total-cost) {HANDLING_COST})))
  (:action place-tray
    :parameters (?p - place)
    :precondition (and (at ?p) (holding-tray))
    :effect (and (tray-at ?p) (handempty) (not (holding-tray))
                 (increase (total-cost) {HANDLING_COST}))))
"""


def problem_pddl(max_safe: int) -> str:
    items = " ".join(ITEMS)
    nexts = " ".join(f"(next {a} {b})" for a, b in itertools.pairwise(COUNTS))
    safe = " ".join(f"(safe {COUNTS[k]})" for k in range(max_safe + 1))
    before = " ".join(f"(before {a} {b})" for a, b in itertools.combinations(ITEMS, 2))
    counter = " ".join(f"(on-counter {i})" for i in ITEMS)
    goal = " ".join(f"(is-set {i})" for i in ITEMS)
    return f"""\
(define (problem dining-table)
  (:domain dining-table)
  (:objects {items} - item)
  (:init (at counter) (handempty) (tray-at counter) (tray-count n0) {counter} {nexts} {safe}
         {before} (= (total-cost) 0))
  (:goal (and {goal}))
  (:metric minimize (total-cost)))
"""


def fall_outcomes(items: tuple[str, ...], p_fall: float) -> list[tuple[str, Decimal, tuple]]:
    """(name, probability, fallen items) of a loaded carry: each item falls independently."""
    p = _decimal(p_fall)
    out = []
    for pattern in itertools.product((False, True), repeat=len(items)):
        fallen = tuple(i for i, f in zip(items, pattern) if f)
        prob = Decimal(1)
        for f in pattern:
            prob *= p if f else 1 - p
        if prob > 0:
            out.append(("fell_" + "_".join(fallen) if fallen else "ok", prob, fallen))
    return out


def outcomes(action: ActionRef, params: Mapping[str, Any]) -> tuple[GroundOutcome, ...]:
    """The named outcomes of a ground action (see the module docstring)."""
    schema, args = action.schema, action.args
    if schema in ("drive", "carry"):
        origin, to = args[:2]
        return (GroundOutcome("ok", 1.0, Effect((f"(at {to})",), (f"(at {origin})",))),)
    if schema.startswith("carry"):
        origin, to, *items = args
        return tuple(
            GroundOutcome(name, float(prob), Effect(
                (f"(at {to})",) + tuple(f"(broken {i})" for i in fallen),
                (f"(at {origin})",) + tuple(f"(on-tray {i})" for i in fallen)))
            for name, prob, fallen in fall_outcomes(tuple(items), float(params["p_fall"])))
    if schema == "pick":
        item, _ = args
        effect = Effect((f"(holding {item})",), ("(handempty)", f"(on-counter {item})"))
    elif schema == "put-on-tray":
        item, n, m = args
        effect = Effect((f"(on-tray {item})", "(handempty)", f"(tray-count {m})"),
                        (f"(holding {item})", f"(tray-count {n})"))
    elif schema == "take-from-tray":
        item, n, m = args
        effect = Effect((f"(holding {item})", f"(tray-count {n})"),
                        ("(handempty)", f"(on-tray {item})", f"(tray-count {m})"))
    elif schema == "set":
        (item,) = args
        effect = Effect((f"(is-set {item})", "(handempty)"), (f"(holding {item})",))
    elif schema == "pick-tray":
        (place,) = args
        effect = Effect(("(holding-tray)",), ("(handempty)", f"(tray-at {place})"))
    elif schema == "place-tray":
        (place,) = args
        effect = Effect((f"(tray-at {place})", "(handempty)"), ("(holding-tray)",))
    else:
        raise ValueError(f"dining_table has no action {schema!r}")
    return (GroundOutcome("ok", 1.0, effect),)


GOAL_TOLERANCE = 0.01
"""Metres an item's centre may be from its setting (x, y and z) at a goal leaf."""


def goal(layout) -> Goal:
    """Every item set (the atoms) and within :data:`GOAL_TOLERANCE` of its setting, none
    broken, the hand empty."""
    conditions = [GoalCondition.near(item, layout.setting_pose(item).position, GOAL_TOLERANCE)
                  for item in ITEMS]
    conditions.append(GoalCondition("hand_empty"))
    return Goal(atoms=tuple(f"(is-set {i})" for i in ITEMS), conditions=tuple(conditions))


def build_instance(params: Mapping[str, Any], seed: int) -> ProblemInstance:
    """The instance for checked parameters and a layout seed."""
    if not 0.0 <= float(params["p_fall"]) < 1.0:
        raise DomainError(f"parameter 'p_fall': {params['p_fall']!r} is not in [0, 1)", "p_fall")
    layout = jittered_layout(seed, float(params["jitter"]))
    scene = dining_scene(layout)
    name = matching_problem(params, PARAMETERS, PROBLEMS) or "custom"
    plain = dict(params)
    return ProblemInstance(
        domain=DOMAIN_NAME,
        name=name,
        key=problem_key(DOMAIN_NAME, name, params, seed),
        domain_pddl=domain_pddl(float(params["p_fall"]), int(params["max_safe"])),
        problem_pddl=problem_pddl(int(params["max_safe"])),
        scene=scene,
        start=start_state(scene),
        refiners=DOMAIN_NAME,
        refiner_params={"layout": layout.to_plain()},
        outcomes=lambda action: outcomes(action, plain),
        domain_sizes=dict(DOMAIN_SIZES),
        goal=goal(layout),
        params=plain,
    )
