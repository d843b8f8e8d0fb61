"""The abstract side of the Keva domain: PPDDL, named outcomes, named problems, the builder.

**The task.** A person puts the planks down one at a time, each at feeder ``a`` with
probability ``p_a`` (0.8, the paper's) or at feeder ``b``; the robot picks each and places it at
its target in the structure (``domains.keva.structure``), in the structure's build order. The
first plank is at ``a``; the place of plank ``i`` has the outcomes ``next_at_a`` and
``next_at_b``: where plank ``i + 1`` appears. The last place has the one outcome ``ok``.

- ``(pick ?p ?l)``: take plank ``?p`` from feeder ``?l``;
- ``(place ?p ?q)``: put ``?p`` at its target; ``?q`` (the next plank) arrives at ``a`` or ``b``;
- ``(place-last ?p)``: put the last plank at its target.

**Why the policy stays linear.** The abstract state after placing plank ``i`` says which planks
are placed and where the next one is, not where the earlier ones came from. The concrete state
agrees: every place ends with the robot back home and the plank snapped to its target, so the
2^(n-1) root-to-leaf paths meet in 2 nodes per plank, and refinement is at most 4 actions per
plank (pick from ``a`` or ``b``, and a place from each of the two grasps).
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
from domains.keva.scene import (
    FEEDERS,
    jittered_layout,
    keva_scene,
    plank_name,
    start_state,
    targets,
)
from domains.keva.structure import load_structure, structure_names

DOMAIN_NAME = "keva"
DOMAIN_SIZES: Mapping[str, int] = {"pick": 4, "place": 2, "place-last": 2}
"""Candidates counted per generator for the p/c order: a plank's top grasps (two wrist turns,
each at the centre or along the plank), and a target placement either way round."""
DIGITS = 12

PARAMETERS = (
    Parameter("structure", "tower-12", "the structure to build: " + ", ".join(structure_names())
              + " (or a path to a structure file)"),
    Parameter("planks", 0, "build only the first planks of the structure (0: all of them)",
              minimum=0, maximum=48),
    Parameter("p_a", 0.8, "probability that a plank is put down at feeder a (else at b)",
              exclusive_minimum=0.0, maximum=1.0),
    Parameter("jitter", 0.02, "largest shift (m) of the build spot and the feeders in x and y, "
              "drawn from the seed", minimum=0.0, maximum=0.05),
)
PROBLEMS = (
    NamedProblem("tower-12", {}, "6 layers of 2 planks, each layer turned 90 degrees"),
    NamedProblem("3pi", {"structure": "3pi"}, "three pi shapes: two standing planks and one "
                 "across them each"),
    NamedProblem("twisted-tower-12", {"structure": "twisted-tower-12"},
                 "12 layers of one plank, each turned 15 degrees"),
    NamedProblem("tower-24", {"structure": "tower-24"}, "12 layers of 2 planks"),
    NamedProblem("twisted-tower-24", {"structure": "twisted-tower-24"},
                 "24 layers of one plank"),
    NamedProblem("tower-4", {"planks": 4}, "the first two layers of tower-12 (a quick one)"),
)


def _split(p: float) -> tuple[Decimal, Decimal]:
    a = Decimal(repr(float(p))).quantize(Decimal(1).scaleb(-DIGITS))
    return a, Decimal(1) - a


def domain_pddl(p_a: float) -> str:
    """The PPDDL domain (the arrival probabilities written in)."""
    a, b = _split(p_a)
    arrive = f"(probabilistic {a} (at ?q a) {b} (at ?q b))" if b > 0 else "(at ?q a)"
    return f"""\
; Keva: pick each plank from the feeder it was put at, place it at its target.
(define (domain keva)
  (:requirements :typing :probabilistic-effects)
  (:types plank feeder)
  (:constants a b - feeder)
  (:predicates (at ?p - plank ?l - feeder) (holding ?p - plank) (handempty)
               (placed ?p - plank) (next ?p ?q - plank) (last ?p - plank))
  (:action pick
    :parameters (?p - plank ?l - feeder)
    :precondition (and (handempty) (at ?p ?l))
    :effect (and (holding ?p) (not (handempty)) (not (at ?p ?l))))
  (:action place
    :parameters (?p ?q - plank)
    :precondition (and (holding ?p) (next ?p ?q))
    :effect (and (placed ?p) (handempty) (not (holding ?p)) {arrive}))
  (:action place-last
    :parameters (?p - plank)
    :precondition (and (holding ?p) (last ?p))
    :effect (and (placed ?p) (handempty) (not (holding ?p)))))
"""


def problem_pddl(n: int) -> str:
    planks = [plank_name(i) for i in range(n)]
    chain = " ".join(f"(next {p} {q})" for p, q in zip(planks, planks[1:]))
    goal = " ".join(f"(placed {p})" for p in planks)
    return f"""\
(define (problem keva-{n})
  (:domain keva)
  (:objects {" ".join(planks)} - plank)
  (:init (handempty) (at {planks[0]} a) {chain} (last {planks[-1]}))
  (:goal (and {goal})))
"""


def outcomes(action: ActionRef, params: Mapping[str, Any]) -> tuple[GroundOutcome, ...]:
    """The named outcomes of a ground action (see the module docstring)."""
    if action.schema == "pick":
        p, feeder = action.args
        return (GroundOutcome("ok", 1.0, Effect((f"(holding {p})",),
                                                 ("(handempty)", f"(at {p} {feeder})"))),)
    placed = Effect((f"(placed {action.args[0]})", "(handempty)"),
                    (f"(holding {action.args[0]})",))
    if action.schema == "place":
        p, q = action.args
        shares = dict(zip(FEEDERS, _split(float(params["p_a"]))))
        return tuple(
            GroundOutcome(f"next_at_{feeder}", float(share),
                          Effect(placed.add + (f"(at {q} {feeder})",), placed.delete))
            for feeder, share in shares.items() if share > 0)
    if action.schema == "place-last":
        return (GroundOutcome("ok", 1.0, placed),)
    raise ValueError(f"keva has no action {action.schema!r}")


GOAL_TOLERANCE = 0.003
"""Metres a plank's centre may be from its target (in x, y and z) at a goal leaf."""


def goal(places: list) -> Goal:
    """Every plank placed (the atoms) and within :data:`GOAL_TOLERANCE` of its target, the
    hand empty."""
    near = tuple(GoalCondition.near(plank_name(i), pose.position, GOAL_TOLERANCE)
                 for i, pose in enumerate(places))
    return Goal(atoms=tuple(f"(placed {plank_name(i)})" for i in range(len(places))),
                conditions=near + (GoalCondition("hand_empty"),))


def build_instance(params: Mapping[str, Any], seed: int) -> ProblemInstance:
    """The instance for checked parameters and a layout seed."""
    try:
        structure = load_structure(params["structure"])
    except ValueError as error:
        raise DomainError(f"parameter 'structure': {error}", "structure") from None
    n = int(params["planks"]) or len(structure.planks)
    if n > len(structure.planks):
        raise DomainError(f"parameter 'planks': {n} is more than the {len(structure.planks)} "
                          f"planks of {structure.name}", "planks")
    if n < 2:
        raise DomainError("parameter 'planks': a structure needs at least 2 planks", "planks")
    layout = jittered_layout(seed, float(params["jitter"]))
    scene = keva_scene(n, layout)
    places = targets(structure, n, layout)
    name = matching_problem(params, PARAMETERS, PROBLEMS) or "custom"
    plain = dict(params)
    return ProblemInstance(
        domain=DOMAIN_NAME,
        name=name,
        key=problem_key(DOMAIN_NAME, name, params, seed),
        domain_pddl=domain_pddl(float(params["p_a"])),
        problem_pddl=problem_pddl(n),
        scene=scene,
        start=start_state(scene, n, layout),
        refiners=DOMAIN_NAME,
        refiner_params={"layout": layout.to_plain(),
                        "targets": [t.to_list() for t in places]},
        outcomes=lambda action: outcomes(action, plain),
        domain_sizes=dict(DOMAIN_SIZES),
        goal=goal(places),
        horizon=2 * n,
        params=plain,
    )
