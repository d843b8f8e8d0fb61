"""Geometric refiners of aircraft inspection (worker side: PyBullet and OMPL).

``make_refiners(world, params)`` gives the refiners of ``fly``, ``inspect``, ``dock``,
``charge`` and ``notify`` for one problem's world; ``params`` is the instance's
``refiner_params`` (the spots' and the dock's hover configurations, the downwind neighbours).

**Flights** are planned in (x, y, z, yaw) with OMPL (RRTConnect on a compound space, the yaw an
SO(2) that wraps), checked against the hangar with PyBullet at the planners' resolution, then
at the validator's (:data:`FINE`). The UAV only ever rests at a hover configuration, so a flight
is one of a few place-to-place paths: each is planned once per world, from a seed drawn from the
two places' names (every worker plans the same path), and kept (:class:`Routes`).

- ``fly(from, to, drift)``: the path ``from -> to``; outcome ``arrived`` ends at ``to``,
  ``drifted`` adds the motion ``to -> drift`` (the outcome's own segment) and ends there;
- ``inspect(spot, drift, step)``: a scan, the UAV turning :data:`SCAN_TURN` each way and back;
  ``found`` / ``found_drifted`` set the ``fault`` flag to the spot, ``clear`` / ``clear_drifted``
  leave it; the drifted ones add the motion ``spot -> drift``;
- ``dock(from, pad)``: the path to the dock; ``charge(pad)``: the battery full again;
  ``notify(who)``: the ``notified`` flag (both stand still: a one-waypoint trajectory).

**The battery** (the scene's :class:`~common.scene.Resource`) falls with every motion. A flight
or an inspection is refused with the failure fact ``(battery-low)`` when, in any of its
outcomes, what is left would not take the UAV from where it ends to the dock (that route's
use): so the dock stays in reach on every branch, and the solver, told that the battery is low,
replans through ``dock`` and ``charge``. From a full battery the fact is ``(out-of-range p)``
for the place ``p`` that would strand the UAV: charging would not help.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import replace
from typing import Any

from common.concrete_state import ConcreteState
from common.refinement import ActionRef, Segment
from common.straight_motion import wrap_angle
from domains.aircraft_inspection.scene import BATTERY_FLAG, DOCK, FAULT_FLAG, NOTIFIED_FLAG
from workers.collision import CollisionChecker
from workers.concretize import Failure
from workers.edge_replay import MAX_JOINT_STEP, MAX_TRANSLATION_STEP
from workers.motion import default_resolution, path_is_valid, plan_motion
from workers.refiner import ActionRefiner, Candidate, Outcomes, RefineContext, concretization
from workers.world import World

Config = tuple[float, ...]
FINE = (MAX_TRANSLATION_STEP,) * 3 + (MAX_JOINT_STEP,)
"""The validator's resolution: every kept path is checked at it."""
SCAN_TURN = 0.6
"""Radians the UAV turns each way while inspecting."""
ROUTE_TRIES = 3
"""Seeds tried for a route before it is given up on (each with the job's motion budget)."""
BATTERY_LOW = "(battery-low)"


class Routes:
    """Collision-free paths between the UAV's hover configurations, planned once and kept."""

    def __init__(self, world: World, places: Mapping[str, Config]) -> None:
        self.world = world
        self.places = dict(places)
        self.spec = world.scene.robot
        self.checker = CollisionChecker(world, None)
        self.resolution = default_resolution(4, 0)
        self._paths: dict[tuple[str, str], tuple[Config, ...]] = {}

    def path(self, a: str, b: str, budget: float) -> tuple[Config, ...] | None:
        """The kept path from place ``a`` to place ``b``, planned now if need be (``None``: no
        path within ``budget`` seconds per try)."""
        kept = self._paths.get((a, b))
        if kept is not None:
            return kept
        start, goal = self.places[a], self.places[b]
        rng = random.Random(f"route/{a}/{b}")
        for _ in range(ROUTE_TRIES):
            plan = plan_motion(start, goal, self.checker.is_valid, self.spec.base_limits,
                               max_time=max(budget, 1e-3), seed=rng.randrange(2**31),
                               resolution=self.resolution, wrapped=self.spec.wrapped)
            if plan.solved and path_is_valid(plan.path, self.checker.is_valid, FINE,
                                             self.spec.wrapped):
                self._paths[a, b] = plan.path
                return plan.path
        return None

    def motion_is_clear(self, path: Sequence[Config]) -> bool:
        return path_is_valid(path, self.checker.is_valid, FINE, self.spec.wrapped)


def _scan(q: Config) -> tuple[Config, ...]:
    x, y, z, yaw = q
    return (q, (x, y, z, wrap_angle(yaw + SCAN_TURN)), (x, y, z, wrap_angle(yaw - SCAN_TURN)), q)


def make_refiners(world: World, params: Mapping[str, Any]) -> dict[str, ActionRefiner]:
    """The aircraft-inspection refiners for ``world`` (see the module docstring)."""
    layout = params["layout"]
    places = {name: tuple(map(float, q)) for name, q in layout["spots"].items()}
    places[DOCK] = tuple(map(float, layout["dock"]))
    routes = Routes(world, places)
    spec = world.scene.robot
    battery = next(r for r in world.scene.resources if r.flag == BATTERY_FLAG)

    def used(path: Sequence[Config]) -> float:
        return battery.used(spec, path)

    def at(state: ConcreteState, place: str, level: float, **flags: Any) -> ConcreteState:
        return replace(_with_flags(state, {BATTERY_FLAG: level, **flags}),
                       robot=spec.config_from_vector(places[place]))

    def reserve(place: str, ctx: RefineContext) -> float | None:
        """What getting from ``place`` to the dock uses (``None``: no route found)."""
        if place == DOCK:
            return 0.0
        home = routes.path(place, DOCK, ctx.motion_budget())
        return None if home is None else used(home)

    def level_of(state: ConcreteState) -> float:
        return float(state.flag(BATTERY_FLAG, 0.0))

    def ends(ctx: RefineContext, start_level: float, ends_at: Mapping[str, tuple[str, float]]
             ) -> Failure | None:
        """A battery-low failure unless every outcome's end (place, level) can reach the dock;
        out of range when the battery was full (charging would not help)."""
        for name, (place, left) in ends_at.items():
            need = reserve(place, ctx)
            if need is None:
                return Failure((), f"no route from {place} to the dock")
            if left < need:
                full = start_level >= battery.capacity - 1e-9
                fact = f"(out-of-range {place})" if full else BATTERY_LOW
                return Failure((fact,), f"outcome {name} would leave {left:.3f} at {place}, "
                               f"less than the {need:.3f} back to the dock"
                               + (" (from a full battery)" if full else ""))
        return None

    def afford(state: ConcreteState, ctx: RefineContext, motion: Sequence[Config], stay: str,
               blown: Sequence[Config], drift: str, names: tuple[str, str]
               ) -> tuple[float, float] | Failure:
        """The levels after ``motion`` ending at ``stay`` and after the drift ``blown`` on to
        ``drift`` (outcomes ``names``), or the failure if either end cannot reach the dock."""
        start = level_of(state)
        level = start - used(motion)
        drifted = level - used(blown)
        failure = ends(ctx, start, {names[0]: (stay, level), names[1]: (drift, drifted)})
        return (level, drifted) if failure is None else failure

    def fly(state: ConcreteState, action: ActionRef, outcomes: Outcomes, ctx: RefineContext
            ) -> Iterator[Candidate]:
        origin, to, drift = action.args
        main = routes.path(origin, to, ctx.motion_budget())
        blown = routes.path(to, drift, ctx.motion_budget())
        if main is None or blown is None:
            yield Failure((), f"no path {origin} -> {to}" if main is None
                          else f"no path {to} -> {drift}")
            return
        levels = afford(state, ctx, main, to, blown, drift, ("arrived", "drifted"))
        if isinstance(levels, Failure):
            yield levels
            return
        level, drifted = levels
        yield concretization(
            action, (("length_m", _length(main)),), (Segment(main),),
            {"arrived": at(state, to, level), "drifted": at(state, drift, drifted)}, outcomes,
            {"drifted": (Segment(blown),)})

    def inspect(state: ConcreteState, action: ActionRef, outcomes: Outcomes,
                ctx: RefineContext) -> Iterator[Candidate]:
        spot, drift, _step = action.args
        scan = _scan(places[spot])
        blown = routes.path(spot, drift, ctx.motion_budget())
        if blown is None:
            yield Failure((), f"no path {spot} -> {drift}")
            return
        if not routes.motion_is_clear(scan):
            yield Failure((), f"no room to scan at {spot}")
            return
        levels = afford(state, ctx, scan, spot, blown, drift, ("clear", "clear_drifted"))
        if isinstance(levels, Failure):
            yield levels
            return
        level, drifted = levels
        successors = {
            "found": at(state, spot, level, **{FAULT_FLAG: spot}),
            "found_drifted": at(state, drift, drifted, **{FAULT_FLAG: spot}),
            "clear": at(state, spot, level),
            "clear_drifted": at(state, drift, drifted),
        }
        drift_motion = (Segment(blown),)
        yield concretization(action, (("scan_rad", SCAN_TURN),), (Segment(scan),), successors,
                             outcomes, {"found_drifted": drift_motion,
                                        "clear_drifted": drift_motion})

    def dock(state: ConcreteState, action: ActionRef, outcomes: Outcomes, ctx: RefineContext
             ) -> Iterator[Candidate]:
        origin, pad = action.args
        home = routes.path(origin, pad, ctx.motion_budget())
        if home is None:
            yield Failure((), f"no path {origin} -> {pad}")
            return
        level = level_of(state) - used(home)
        if level < 0:
            yield Failure((BATTERY_LOW,), f"the battery runs out {-level:.3f} short of the dock")
            return
        yield concretization(action, (("length_m", _length(home)),), (Segment(home),),
                             {"ok": at(state, pad, level)}, outcomes)

    def still(update) -> ActionRefiner:
        def generate(state: ConcreteState, action: ActionRef, outcomes: Outcomes,
                     ctx: RefineContext) -> Iterator[Candidate]:
            q = spec.vector_from_config(state.robot)
            yield concretization(action, (), (Segment((q,)),),
                                 {"ok": _with_flags(state, update(state))}, outcomes)
        return generate

    return {
        "fly": ActionRefiner("fly", fly),
        "inspect": ActionRefiner("inspect", inspect),
        "dock": ActionRefiner("dock", dock),
        "charge": ActionRefiner("charge", still(lambda s: {BATTERY_FLAG: battery.capacity})),
        "notify": ActionRefiner("notify", still(lambda s: {NOTIFIED_FLAG: True})),
    }


def _with_flags(state: ConcreteState, flags: Mapping[str, Any]) -> ConcreteState:
    """``state`` with ``flags`` set (the state sorts them)."""
    return replace(state, flags=tuple((dict(state.flags) | dict(flags)).items()))


def _length(path: Sequence[Config]) -> float:
    """Metres the UAV's position travels along ``path``."""
    return sum(math.dist(a[:3], b[:3]) for a, b in zip(path, path[1:]))
