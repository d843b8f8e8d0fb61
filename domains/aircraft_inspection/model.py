"""The abstract side of aircraft inspection: PPDDL, named outcomes, domain sizes, the builder.

**The abstract model.** A UAV starts on its charging dock. One part of the aircraft is faulty,
uniformly at random over the ``n_locations`` inspection spots (each spot looks at one part). The
goal is that the fault is located and the supervisor notified.

- ``(fly ?from ?to ?drift)``: to spot ``?to``; outcome ``arrived`` (probability ``1 - drift``) or
  ``drifted`` (``drift``): the UAV ends at ``?drift``, the spot *downwind* of ``?to`` (a draught
  blows through the hangar from the door, so a drift always goes the same way round);
- ``(inspect ?l ?drift ?s)``: inspect the part at spot ``?l`` (not cleared in this round) at
  progress step ``?s``. The sensor misses a fault with probability ``q``, and the UAV may drift
  to ``?drift`` while inspecting (``inspect_drift``). Outcomes ``found``, ``found_drifted``,
  ``clear``, ``clear_drifted``;
- ``(dock ?from ?pad)`` and ``(charge ?pad)``: fly to the dock, charge there (it needs the
  learned fact ``(battery-low)`` and removes it);
- ``(notify ?who)``: tell the supervisor, from anywhere, once the fault is located.

**The belief, exactly and finitely.** With a uniform prior and a sensor that misses with
probability ``q``, after ``k`` spots came up clear in the current round the fault is at each
uncleared spot with probability ``1 / (n - k + k q)`` (and at each cleared one with ``q`` times
that), so an inspection finds it with probability ``(1 - q) / (n - k + k q)``: it depends on
``k`` alone. When the last spot of a round comes up clear, every spot has been missed once and
the posterior is uniform again: the next round starts with nothing cleared. So the abstract state
keeps the cleared spots of the round and a progress step ``s = round * n + k`` (``(progress
s<i>)``); after ``rounds`` rounds the UAV gives up (no progress atom: a dead end, probability
``q ** rounds``). The progress step is an argument of ``inspect`` because a refiner's named
outcomes are a function of the ground action.

**The horizon.** A drift can send the UAV back to where it was, so the unbounded policy tree
is infinite; plans are made for a finite ``horizon`` (steps), and a branch that uses it up is a
cut-off leaf. The default, ``2 n + 4``, leaves room for a round, a few drifts and a trip to the
dock (``docs/architecture.md`` and ``bench/aircraft.py`` give the goal probabilities and tree
sizes it leads to).

**The battery** is not in the abstract model: ``fly`` and ``inspect`` only need ``(not
(battery-low))``, an open predicate that refinement reports when a trajectory would leave too
little charge to get back to the dock (``refiners``). The solver then replans from that node,
through ``dock`` and ``charge``. When even a full battery would not do (the UAV has just
charged), the fact is ``(out-of-range ?p)`` for the place that cannot be left again: no flight
goes there (or may drift there) any more, and a fault there cannot be found.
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
from domains.aircraft_inspection.scene import (
    DOCK,
    NOTIFIED_FLAG,
    SUPERVISOR,
    hangar_scene,
    spot_names,
    start_state,
)

DOMAIN_NAME = "aircraft_inspection"
OPEN_PREDICATES = ("battery-low", "out-of-range")
DOMAIN_SIZES: Mapping[str, int] = {"fly": 1, "inspect": 1, "dock": 1, "charge": 1, "notify": 1}
"""Every generator has one candidate: paths between spots are planned once per world and kept
(``refiners``), so each action has one concretization."""
DIGITS = 12
"""Decimal places of the outcome probabilities written into the PPDDL (they sum to exactly 1)."""

PARAMETERS = (
    Parameter("n_locations", 6, "inspection spots around the aircraft, one part each",
              minimum=3, maximum=8),
    Parameter("q", 0.1, "probability that the sensor misses the fault at the right spot "
              "(the paper: 0.05, 0.1, 0.15)", minimum=0.0, exclusive_maximum=1.0),
    Parameter("drift", 0.05, "probability that a flight drifts to the spot downwind of its "
              "target", minimum=0.0, exclusive_maximum=1.0),
    Parameter("inspect_drift", 0.05, "probability that the UAV drifts downwind while "
              "inspecting", minimum=0.0, exclusive_maximum=1.0),
    Parameter("rounds", 1, "times every spot may be inspected before the UAV gives up",
              minimum=1, maximum=3),
    Parameter("battery", 1.0, "charge at the start, as a fraction of the capacity",
              minimum=0.0, maximum=1.0),
    Parameter("range_m", 60.0, "metres the UAV flies on a full charge", minimum=5.0,
              maximum=1000.0),
    Parameter("horizon", 0, "abstract steps a plan may take (0: 2 n + 4, enough for one "
              "round, a few drifts and a trip to the dock); O(4^horizon) branches",
              minimum=0, maximum=64),
    Parameter("jitter", 0.1, "largest shift (m) of the aircraft in x and y, drawn from the "
              "seed (0: the nominal layout)", minimum=0.0, maximum=0.3),
)
PROBLEMS = (
    NamedProblem("aircraft-6", {}, "6 spots, sensor miss 0.1 (the paper's middle variation)"),
    NamedProblem("aircraft-4", {"n_locations": 4}, "4 spots"),
    NamedProblem("aircraft-8", {"n_locations": 8}, "8 spots: a larger tree"),
    NamedProblem("aircraft-6-q0.05", {"q": 0.05}, "6 spots, sensor miss 0.05"),
    NamedProblem("aircraft-6-q0.15", {"q": 0.15}, "6 spots, sensor miss 0.15"),
    NamedProblem("aircraft-4-low-battery", {"n_locations": 4, "battery": 0.15},
                 "starts nearly empty: the first plan has no refinement until the UAV charges"),
    NamedProblem("aircraft-6-short-range", {"range_m": 42.0, "horizon": 18},
                 "one charge does not cover the tour: the UAV flies back to charge on the way"),
)


def _decimal(value: float) -> Decimal:
    return Decimal(repr(float(value)))


def _split(total: Decimal, fraction: Decimal) -> tuple[Decimal, Decimal]:
    """``total`` as (``total * (1 - fraction)``, the rest), rounded, summing to ``total``."""
    stay = (total * (1 - fraction)).quantize(Decimal(1).scaleb(-DIGITS))
    return stay, total - stay


def found_probability(n: int, k: int, q: float) -> Decimal:
    """Probability that inspecting an uncleared spot finds the fault after ``k`` of the ``n``
    spots came up clear in this round (see the module docstring)."""
    value = (1 - _decimal(q)) / (n - k + k * _decimal(q))
    return value.quantize(Decimal(1).scaleb(-DIGITS))


def _step(i: int) -> str:
    return f"s{i}"


def inspect_outcomes(n: int, step: int, q: float, drift: float
                     ) -> tuple[tuple[str, Decimal, tuple[str, ...], tuple[str, ...]], ...]:
    """``(name, probability, add, delete)`` of inspecting a spot at progress ``step``, with
    ``?l`` and ``?drift`` left as those words (:func:`outcomes` and the PPDDL fill them in)."""
    k = step % n  # spots cleared in this round
    pf = found_probability(n, k, q)
    found_stay, found_drift = _split(pf, _decimal(drift))
    clear_stay, clear_drift = _split(1 - pf, _decimal(drift))
    moved = (("(at ?drift)",), ("(at ?l)",))
    found = (("(located)",), ())
    if k < n - 1:
        clear = (("(cleared ?l)", f"(progress {_step(step + 1)})"),
                 (f"(progress {_step(step)})",))
    else:  # the round is over: nothing cleared, the next round (if any) starts
        clear = ((f"(progress {_step(step + 1)})",), (f"(progress {_step(step)})",)
                 + tuple(f"(cleared {spot})" for spot in spot_names(n)))
    return (
        ("found", found_stay, found[0], found[1]),
        ("found_drifted", found_drift, found[0] + moved[0], found[1] + moved[1]),
        ("clear", clear_stay, clear[0], clear[1]),
        ("clear_drifted", clear_drift, clear[0] + moved[0], clear[1] + moved[1]),
    )


def _conjunction(add: tuple[str, ...], delete: tuple[str, ...]) -> str:
    parts = [*add, *(f"(not {a})" for a in delete)]
    return parts[0] if len(parts) == 1 else "(and " + " ".join(parts) + ")"


def domain_pddl(n: int, q: float, drift: float, inspect_drift: float, rounds: int) -> str:
    """The PPDDL domain for the instance's parameters (the probabilities are written in)."""
    spots = " ".join(spot_names(n))
    steps = " ".join(_step(i) for i in range(rounds * n + 1))
    arrive, drifted = _split(Decimal(1), _decimal(drift))
    whens = []
    for step in range(rounds * n):
        branches = []
        for _, p, add, delete in inspect_outcomes(n, step, q, inspect_drift):
            if p > 0:
                add = tuple(a for a in add if a != f"(progress {_step(rounds * n)})")
                branches.append(f"{p} {_conjunction(add, delete)}")
        whens.append(f"      (when (= ?s {_step(step)})\n        (probabilistic "
                     + "\n                       ".join(branches) + "))")
    fly_effect = (f"(probabilistic {arrive} (at ?to) {drifted} (at ?drift))" if drifted > 0
                  else "(at ?to)")
    return f"""\
; aircraft inspection: n = {n} spots, sensor miss q = {q}, {rounds} round(s).
(define (domain aircraft-inspection)
  (:requirements :typing :equality :negative-preconditions :conditional-effects
                 :probabilistic-effects)
  (:types place step agent)
  (:constants {DOCK} {spots} - place {steps} - step {SUPERVISOR} - agent)
  (:predicates (at ?p - place) (spot ?p - place) (pad ?p - place) (downwind ?p ?d - place)
               (cleared ?p - place) (progress ?s - step) (located) (notified ?a - agent)
               (battery-low) (out-of-range ?p - place))
  (:action fly
    :parameters (?from ?to ?drift - place)
    :precondition (and (at ?from) (spot ?to) (downwind ?to ?drift) (not (= ?from ?to))
                       (not (located)) (not (battery-low)) (not (out-of-range ?to))
                       (not (out-of-range ?drift)))
    :effect (and (not (at ?from)) {fly_effect}))
  (:action inspect
    :parameters (?l ?drift - place ?s - step)
    :precondition (and (at ?l) (spot ?l) (downwind ?l ?drift) (not (cleared ?l)) (progress ?s)
                       (not (located)) (not (battery-low)) (not (out-of-range ?drift)))
    :effect (and
{chr(10).join(whens)}))
  (:action dock
    :parameters (?from ?p - place)
    :precondition (and (at ?from) (pad ?p) (not (= ?from ?p)))
    :effect (and (not (at ?from)) (at ?p)))
  (:action charge
    :parameters (?p - place)
    :precondition (and (at ?p) (pad ?p) (battery-low))
    :effect (not (battery-low)))
  (:action notify
    :parameters (?a - agent)
    :precondition (located)
    :effect (notified ?a)))
"""


def downwind(n: int) -> dict[str, str]:
    """The spot each spot's drift ends at: the next one round the aircraft."""
    names = spot_names(n)
    return {names[i]: names[(i + 1) % n] for i in range(n)}


def problem_pddl(n: int) -> str:
    spots = spot_names(n)
    statics = " ".join([f"(spot {s})" for s in spots] + [f"(pad {DOCK})"]
                       + [f"(downwind {a} {b})" for a, b in downwind(n).items()])
    return f"""\
(define (problem aircraft-inspection-{n})
  (:domain aircraft-inspection)
  (:init (at {DOCK}) (progress {_step(0)}) {statics})
  (:goal (and (located) (notified {SUPERVISOR}))))
"""


def outcomes(action: ActionRef, params: Mapping[str, Any]) -> tuple[GroundOutcome, ...]:
    """The named outcomes of a ground action (see the module docstring)."""
    n, rounds = int(params["n_locations"]), int(params["rounds"])
    if action.schema == "fly":
        origin, to, drift = action.args
        arrive, drifted = _split(Decimal(1), _decimal(params["drift"]))
        out = [GroundOutcome("arrived", float(arrive),
                             Effect((f"(at {to})",), (f"(at {origin})",)))]
        if drifted > 0:
            out.append(GroundOutcome("drifted", float(drifted),
                                     Effect((f"(at {drift})",), (f"(at {origin})",))))
        return tuple(out)
    if action.schema == "inspect":
        spot, drift, step = action.args
        index = int(step[1:])
        if not 0 <= index < rounds * n:
            raise ValueError(f"{action.name}: no progress step {step!r}")
        last = f"(progress {_step(rounds * n)})"

        def ground(atoms: tuple[str, ...]) -> tuple[str, ...]:
            return tuple(a.replace("?drift", drift).replace("?l", spot) for a in atoms)

        return tuple(
            GroundOutcome(name, float(p), Effect(
                tuple(a for a in ground(add) if a != last), ground(delete)))
            for name, p, add, delete in inspect_outcomes(n, index, float(params["q"]),
                                                         float(params["inspect_drift"]))
            if p > 0)
    if action.schema == "dock":
        origin, pad = action.args
        return (GroundOutcome("ok", 1.0, Effect((f"(at {pad})",), (f"(at {origin})",))),)
    if action.schema == "charge":
        return (GroundOutcome("ok", 1.0, Effect((), ("(battery-low)",))),)
    if action.schema == "notify":
        (who,) = action.args
        return (GroundOutcome("ok", 1.0, Effect((f"(notified {who})",))),)
    raise ValueError(f"aircraft_inspection has no action {action.schema!r}")


def goal() -> Goal:
    """The fault located and the supervisor notified (the ``notified`` flag set)."""
    return Goal(atoms=("(located)", f"(notified {SUPERVISOR})"),
                conditions=(GoalCondition("flag", name=NOTIFIED_FLAG, value=True),))


def instance_name(params: Mapping[str, Any]) -> str:
    """The first named problem whose parameters are ``params``, else ``custom``."""
    return matching_problem(params, PARAMETERS, PROBLEMS) or "custom"


def build_instance(params: Mapping[str, Any], seed: int) -> ProblemInstance:
    """The instance for checked parameters and a layout seed."""
    n = int(params["n_locations"])
    for name in ("q", "drift", "inspect_drift"):
        if not 0.0 <= float(params[name]) < 1.0:
            raise DomainError(f"parameter {name!r}: {params[name]!r} is not in [0, 1)", name)
    scene, layout = hangar_scene(n, seed, float(params["jitter"]), float(params["range_m"]))
    name = instance_name(params)
    plain = dict(params)
    return ProblemInstance(
        domain=DOMAIN_NAME,
        name=name,
        key=problem_key(DOMAIN_NAME, name, params, seed),
        domain_pddl=domain_pddl(n, float(params["q"]), float(params["drift"]),
                                float(params["inspect_drift"]), int(params["rounds"])),
        problem_pddl=problem_pddl(n),
        scene=scene,
        start=start_state(scene, float(params["battery"])),
        refiners=DOMAIN_NAME,
        refiner_params={"layout": layout, "downwind": downwind(n)},
        outcomes=lambda action: outcomes(action, plain),
        domain_sizes=dict(DOMAIN_SIZES),
        goal=goal(),
        open_predicates=OPEN_PREDICATES,
        horizon=int(params["horizon"]) or 2 * n + 4,
        params=plain,
    )


__all__ = ["DOMAIN_NAME", "PARAMETERS", "PROBLEMS",
           "build_instance", "domain_pddl", "outcomes"]
