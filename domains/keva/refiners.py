"""The Keva refiners (the geometric side; loaded by workers only).

``make_refiners(world, params)`` is registered in the ``stamp.refiners`` group as ``keva``. It is
the toolkit's pick and place (``workers.manip.pick_place``) on planks:

- **pick(plank, feeder)**: the box grasps of ``workers.manip.grasps`` (the top pinch across the
  plank's width first, fingertips clear of the table), the toolkit's approach and lift;
- **place(plank, next)** and **place-last(plank)**: at the plank's target in the structure
  (``workers.manip.placements.target_placements``, within :data:`TARGET_POSITION_TOL` and
  :data:`TARGET_YAW_TOL`, released :data:`PLACE_CLEARANCE` above it), the descent, the retreat and
  a planned motion back to the home configuration; the plank is *snapped* to its target (the
  release is within a millimetre of it) so that the states after placing a plank are equal
  whatever the path, and merge. ``place`` then has its outcomes ``next_at_a`` / ``next_at_b``:
  the next plank appears at that feeder (its ``hidden`` flag false), where the validator checks
  it touches nothing.

**Which way round.** A plank looks the same turned by 180 degrees about any of its axes, so a
target has four equal poses. Every plank is taken from a feeder by a top grasp, so the approach
at the target is the plank's own -z axis, and the hand is on the side -z points away from.
:func:`target_variants` orders the poses that are not reached from below: the most downward
approach first; then the hand away from the planks placed before (a second leg of a pi is
gripped from the side away from the first, not with the hand against it); then away from the
robot; then the heading nearest the feeder's. Placements try the first pose, then the second,
and the plank is snapped to the pose its placement aimed at. The order depends on the structure
alone, so the paths that share a plank's first choice snap it to the same pose and merge.

Keva has no open predicates: a candidate that fails is a failure without facts.
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.concrete_state import ConcreteState, Pose
from common.pick_place import PickPlaceParams, Region
from common.refinement import ActionConcretization, ActionRef
from common.scene import Shape
from domains.keva.scene import HIDDEN_FLAG, Layout, plank_name
from workers.concretize import Failure
from workers.ik import pose_error
from workers.manip import pick_place
from workers.manip.pick_place import toolkit_action, toolkit_candidates
from workers.manip.placements import target_placements
from workers.manip.poses import axes, multiply
from workers.refiner import ActionRefiner, Outcomes, RefineContext, concretization
from workers.world import World

PLACE_CLEARANCE = 0.0003
"""Metres above its target a plank is released at (within the snap tolerance)."""
TARGET_POSITION_TOL = 0.0003
"""Metres (x and y) a placement after the first may be off the target."""
TARGET_YAW_TOL = 0.003
"""Radians a placement after the first may be turned from the target."""
APPROACH_DISTANCE = 0.05
"""Metres between the pre-grasp and the grasp, and of the descent onto a target."""
LIFT_HEIGHT = 0.05
"""Metres a plank is lifted off the feeder after the grasp."""


@dataclass(frozen=True, eq=False)
class _Setting:
    layout: Layout
    library: Mapping[str, ActionRefiner]


def _pick(setting: _Setting, state: ConcreteState, action: ActionRef, expected: Outcomes,
          ctx: RefineContext) -> Iterator[ActionConcretization | Failure]:
    plank, _ = action.args
    for c in toolkit_candidates(setting.library["pick"], toolkit_action("pick", plank), state,
                                ctx):
        if isinstance(c, Failure):
            yield c
            continue
        yield concretization(action, c.values, c.segments, {"ok": c.outcome("ok").state},
                             expected)


def _arrival(setting: _Setting, state: ConcreteState, plank: str, feeder: str
             ) -> ConcreteState:
    """``state`` with ``plank`` put down at ``feeder`` (no longer hidden)."""
    objects = tuple((n, pose) for n, pose in state.objects if n != plank)
    objects += ((plank, setting.layout.feeder_pose(feeder)),)
    flag = HIDDEN_FLAG.format(plank=plank)
    flags = tuple((n, v) for n, v in state.flags if n != flag) + ((flag, False),)
    return ConcreteState(state.robot, objects, None, flags)


def _place(setting: _Setting, state: ConcreteState, action: ActionRef, expected: Outcomes,
           ctx: RefineContext) -> Iterator[ActionConcretization | Failure]:
    plank = action.args[0]
    for c in toolkit_candidates(setting.library["place"], toolkit_action("place", plank),
                                state, ctx):
        if isinstance(c, Failure):
            yield c
            continue
        placed = c.outcome("ok").state
        if action.schema == "place-last":
            successors = {"ok": placed}
        else:
            following = action.args[1]
            successors = {o.name: _arrival(setting, placed, following,
                                           o.name.removeprefix("next_at_")) for o in expected}
        yield concretization(action, c.values, c.segments, successors, expected)


HALF_TURNS = ((0.0, 0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0),
              (0.0, 0.0, 1.0, 0.0))
"""The identity and the half turns about a box's x, y and z axes (its symmetries)."""
TRIES_PER_VARIANT = 3
"""Placements aimed at one of a target's poses before the next is tried."""


def _unit_xy(v) -> np.ndarray:
    out = np.array((v[0], v[1], 0.0), dtype=float)
    norm = float(np.linalg.norm(out))
    return out / norm if norm > 1e-9 else out


def target_variants(targets: Sequence[Pose], robot_xy: tuple[float, float]
                    ) -> list[tuple[Pose, ...]]:
    """For each target, its equal poses not reached from below, best first (module
    docstring)."""
    out: list[tuple[Pose, ...]] = []
    for i, target in enumerate(targets):
        position = np.asarray(target.position)
        outward = _unit_xy(position - np.array((*robot_xy, 0.0)))
        earlier = (_unit_xy(np.mean([t.position for t in targets[:i]], axis=0) - position)
                   if i else np.zeros(3))
        poses = []
        for turn in HALF_TURNS:
            pose = multiply(target, Pose((0.0, 0.0, 0.0), turn))
            r = axes(pose.orientation)
            approach = -r[:, 2]
            if approach[2] > 0.3:
                continue
            rank = (round(float(approach[2]), 3), -round(float(approach @ earlier), 2),
                    -round(float(approach @ outward), 2), -float(r[0, 0]))
            poses.append((rank, pose))
        out.append(tuple(pose for _, pose in sorted(poses, key=lambda rp: rp[0])))
    return out


def _nearest(poses: Sequence[Pose], placement: Pose) -> Pose:
    return min(poses, key=lambda pose: pose_error(pose, placement)[1])


def make_refiners(world: World, params: Mapping[str, Any]) -> dict[str, ActionRefiner]:
    """The pick, place and place-last refiners for ``world`` (see the module docstring)."""
    layout = Layout.from_plain(params["layout"])
    base = world.scene.robot.base_pose.position
    variants = target_variants([Pose.from_list(t) for t in params["targets"]],
                               (base[0], base[1]))
    targets = {plank_name(i): poses for i, poses in enumerate(variants)}
    unused = Region("unused", (0.0, 0.0), (0.0, 0.0), 0.0)
    pp_params = PickPlaceParams(regions=(unused,), default_region="unused",
                                approach_distance=APPROACH_DISTANCE, lift_height=LIFT_HEIGHT,
                                place_clearance=PLACE_CLEARANCE)

    def placements(action: ActionRef, state: ConcreteState, shape: Shape,
                   rng: random.Random) -> Iterator[Pose]:
        streams = [target_placements(pose, rng, clearance=PLACE_CLEARANCE,
                                     position_tol=TARGET_POSITION_TOL, yaw_tol=TARGET_YAW_TOL)
                   for pose in targets[action.args[0]]]
        while True:
            for stream in streams:
                yield from itertools.islice(stream, TRIES_PER_VARIANT)

    library = pick_place.make_refiners(world, pp_params.to_plain(), placements=placements,
                                       return_home=True,
                                       snap=lambda action, placement: _nearest(
                                           targets[action.args[0]], placement))
    setting = _Setting(layout, library)

    def bind(fn):
        return lambda state, action, outcomes, ctx: fn(setting, state, action, outcomes, ctx)

    return {"pick": ActionRefiner("pick", bind(_pick)),
            "place": ActionRefiner("place", bind(_place)),
            "place-last": ActionRefiner("place-last", bind(_place))}
