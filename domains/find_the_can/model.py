"""The abstract side of find-the-can: PPDDL, named outcomes, domain sizes, the problem builder.

**The abstract model.** The abstract state is a belief about where the can is. At the start the
can's location is unknown (``(unlocated can)``): it is in the upper drawer with probability
``p_upper`` and in the lower one otherwise. Opening a drawer reveals the truth, so its outcome
distribution is the prior whichever drawer is opened; afterwards the location is known
(``(in can upper)`` or ``(in can lower)``) and opening the drawer that holds the can finds it for
sure. Because a refiner's named outcomes are a function of the ground action alone (not of the
state), what is known is an argument of ``open``:

- ``(open ?d ?c prior)``: open drawer ``?d`` not knowing where ``?c`` is. Outcomes ``found``
  (``?c`` is in ``?d``; probability the prior of ``?d``) and ``empty`` (``?c`` is in the other
  drawer; the prior of the other drawer);
- ``(open ?d ?c known)``: open drawer ``?d`` known to hold ``?c``. One outcome, ``found``;
- ``(close ?d)``: close the open drawer ``?d``, which holds no can. One outcome, ``ok``;
- ``(pick ?c ?d)``: pick ``?c`` from the open drawer ``?d``. One outcome, ``ok``.

The cabinet has an **interlock** (as filing cabinets do, against tipping): a drawer opens only
while the other one is closed. The geometry needs it: an open upper drawer overhangs the lower
drawer's lip and the can found below it (see ``scene``). So when the first drawer is empty the
robot closes it before opening the other one. With the default prior the optimal policy opens the
upper drawer first: found (p) -> pick, 2 actions; empty (1 - p) -> close, open the lower one,
pick, 4 actions. Expected cost ``2p + 4(1 - p)`` (2.8 for p = 0.6; the lower drawer first costs
``2(1 - p) + 4p`` = 3.2), goal probability 1.

The prior is part of the domain text (PPDDL probabilities are numbers in the action schema), so
:func:`domain_pddl` writes it for the instance's ``p_upper``.
"""

from __future__ import annotations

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
from domains.find_the_can.scene import (
    CAN,
    DRAWERS,
    find_the_can_scene,
    jittered_layout,
    start_state,
)

DOMAIN_NAME = "find_the_can"
"""The registry name (also the refiner library's name)."""
PRIOR, KNOWN = "prior", "known"
"""The belief arguments of ``open``."""
OPEN_DOMAIN_SIZE = 4
"""Lip grasps the open (and close) generator is counted as having: 2 families (the hand's finger
axis up or down) with 2 lateral offsets each."""
PICK_DOMAIN_SIZE = 12
"""Can grasps of the pick generator (``common.pick_place.GRASP_FAMILIES``: 4 top, 8 side)."""
DOMAIN_SIZES: Mapping[str, int] = {
    "open": OPEN_DOMAIN_SIZE, "close": OPEN_DOMAIN_SIZE, "pick": PICK_DOMAIN_SIZE,
}

PARAMETERS = (
    Parameter("p_upper", 0.6, "probability that the can is in the upper drawer (0 < p < 1)",
              exclusive_minimum=0.0, exclusive_maximum=1.0),
    Parameter("jitter", 0.02, "largest shift (m) of the cabinet in x and y, drawn from the seed "
              "(0: the nominal layout)", minimum=0.0, maximum=0.05),
)
PROBLEMS = (
    NamedProblem("find-the-can", {}, "the paper's problem: upper drawer 0.6, lower 0.4"),
    NamedProblem("find-the-can-lower-likely", {"p_upper": 0.3},
                 "the can is more likely in the lower drawer (0.7): open it first"),
)

_DOMAIN_TEMPLATE = """\
; find-the-can: a robot opens drawers to find a can, then picks it (p_upper = {p_upper}).
(define (domain find-the-can)
  (:requirements :typing :equality :negative-preconditions :disjunctive-preconditions
                 :conditional-effects :probabilistic-effects)
  (:types drawer can belief)
  (:constants upper lower - drawer prior known - belief)
  (:predicates (closed ?d - drawer) (opened ?d - drawer) (unlocated ?c - can)
               (in ?c - can ?d - drawer) (handempty) (holding ?c - can))
  ; Open a drawer (the cabinet's interlock: only while every other drawer is closed). Not knowing
  ; where the can is (prior), opening any drawer reveals where it is, with the prior's
  ; probabilities; knowing (known), the drawer must be the one holding it.
  (:action open
    :parameters (?d - drawer ?c - can ?b - belief)
    :precondition (and (handempty) (closed ?d)
                       (forall (?e - drawer) (or (= ?e ?d) (closed ?e)))
                       (or (and (= ?b prior) (unlocated ?c))
                           (and (= ?b known) (in ?c ?d))))
    :effect (and (not (closed ?d)) (opened ?d)
                 (when (= ?b prior)
                   (and (not (unlocated ?c))
                        (probabilistic {p_upper} (in ?c upper) {p_lower} (in ?c lower))))))
  ; Close an open drawer that holds no can (known).
  (:action close
    :parameters (?d - drawer)
    :precondition (and (handempty) (opened ?d) (not (exists (?c - can) (in ?c ?d))))
    :effect (and (closed ?d) (not (opened ?d))))
  (:action pick
    :parameters (?c - can ?d - drawer)
    :precondition (and (handempty) (opened ?d) (in ?c ?d))
    :effect (and (not (handempty)) (holding ?c) (not (in ?c ?d)))))
"""

PROBLEM_PDDL = """\
(define (problem find-the-can)
  (:domain find-the-can)
  (:objects can - can)
  (:init (handempty) (closed upper) (closed lower) (unlocated can))
  (:goal (holding can)))
"""


def _decimal_prior(p_upper: float) -> dict[str, Decimal]:
    # Decimal: the PPDDL parser adds probabilities exactly, so the two must sum to exactly 1.
    upper = Decimal(repr(float(p_upper)))
    return {"upper": upper, "lower": Decimal(1) - upper}


def prior(p_upper: float) -> dict[str, float]:
    """The prior over the can's drawer (the numbers the PPDDL states, as floats)."""
    return {d: float(p) for d, p in _decimal_prior(p_upper).items()}


def domain_pddl(p_upper: float) -> str:
    """The PPDDL domain for a prior ``p_upper`` (in (0, 1))."""
    belief = _decimal_prior(p_upper)
    return _DOMAIN_TEMPLATE.format(p_upper=belief["upper"], p_lower=belief["lower"])


def _other(drawer: str) -> str:
    return next(d for d in DRAWERS if d != drawer)


def outcomes(action: ActionRef, p_upper: float) -> tuple[GroundOutcome, ...]:
    """The named outcomes of a ground ``open``, ``close`` or ``pick`` (see the module docstring),
    with the effects of the PPDDL outcomes they stand for."""
    if action.schema == "open":
        drawer, can, belief = open_args(action)
        opened = (f"(opened {drawer})",)
        if belief == KNOWN:
            return (GroundOutcome("found", 1.0, Effect(opened, (f"(closed {drawer})",))),)
        other = _other(drawer)
        learned = (f"(closed {drawer})", f"(unlocated {can})")
        odds = prior(p_upper)
        return (
            GroundOutcome("found", odds[drawer],
                          Effect(opened + (f"(in {can} {drawer})",), learned)),
            GroundOutcome("empty", odds[other],
                          Effect(opened + (f"(in {can} {other})",), learned)),
        )
    if action.schema == "close":
        (drawer,) = close_args(action)
        return (GroundOutcome("ok", 1.0, Effect((f"(closed {drawer})",), (f"(opened {drawer})",))),)
    if action.schema == "pick":
        can, drawer = pick_args(action)
        return (GroundOutcome("ok", 1.0, Effect((f"(holding {can})",),
                                                ("(handempty)", f"(in {can} {drawer})"))),)
    raise ValueError(f"find_the_can has no action {action.schema!r}")


def open_args(action: ActionRef) -> tuple[str, str, str]:
    """``(drawer, can, belief)`` of a ground open; ``ValueError`` if it is not one."""
    if len(action.args) != 3 or action.args[0] not in DRAWERS or action.args[2] not in (
        PRIOR, KNOWN
    ):
        raise ValueError(f"{action.name} is not a ground open(drawer, can, prior|known)")
    drawer, can, belief = action.args
    return drawer, can, belief


def close_args(action: ActionRef) -> tuple[str]:
    """``(drawer,)`` of a ground close; ``ValueError`` if it is not one."""
    if len(action.args) != 1 or action.args[0] not in DRAWERS:
        raise ValueError(f"{action.name} is not a ground close(drawer)")
    return (action.args[0],)


def pick_args(action: ActionRef) -> tuple[str, str]:
    """``(can, drawer)`` of a ground pick; ``ValueError`` if it is not one."""
    if len(action.args) != 2 or action.args[1] not in DRAWERS:
        raise ValueError(f"{action.name} is not a ground pick(can, drawer)")
    can, drawer = action.args
    return can, drawer


def goal() -> Goal:
    """Holding the can."""
    return Goal(atoms=(f"(holding {CAN})",), conditions=(GoalCondition("held", object=CAN),))


def instance_name(params: Mapping[str, Any]) -> str:
    """The first named problem whose parameters are ``params``, else ``custom``."""
    return matching_problem(params, PARAMETERS, PROBLEMS) or "custom"


def build_instance(params: Mapping[str, Any], seed: int) -> ProblemInstance:
    """The instance for checked parameters ``p_upper`` and ``jitter`` and a layout seed."""
    p_upper = float(params["p_upper"])
    jitter = float(params["jitter"])
    if not 0.0 < p_upper < 1.0:
        raise DomainError(f"parameter 'p_upper': {p_upper!r} is not strictly between 0 and 1",
                          "p_upper")
    if not 0.0 <= jitter <= 0.05:
        raise DomainError(f"parameter 'jitter': {jitter!r} is not in [0, 0.05] m", "jitter")
    layout = jittered_layout(seed, jitter)
    scene = find_the_can_scene(layout)
    name = instance_name(params)
    return ProblemInstance(
        domain=DOMAIN_NAME,
        name=name,
        key=problem_key(DOMAIN_NAME, name, params, seed),
        domain_pddl=domain_pddl(p_upper),
        problem_pddl=PROBLEM_PDDL,
        scene=scene,
        start=start_state(scene),
        refiners=DOMAIN_NAME,
        refiner_params={"layout": layout.to_plain()},
        outcomes=lambda action: outcomes(action, p_upper),
        domain_sizes=dict(DOMAIN_SIZES),
        goal=goal(),
        open_predicates=(),
        horizon=None,
        params=dict(params),
    )
