"""Geometric refiners of find-the-can (worker side: PyBullet and OMPL).

``make_refiners(world, params)`` gives the refiners of ``open``, ``close`` and ``pick`` for one
problem's world; ``params`` is the instance's plain ``refiner_params`` (the layout). The
outcomes (names, probabilities, effects) come with each job step; the refiners know what each
name means concretely.

**open(drawer, can, belief)** and **close(drawer)** slide a drawer (:func:`_try_slide`): for each
lip grasp (:func:`lip_grasps`: the gripper pointing into the cabinet and 50 degrees down, the
lip between the fingers), IK for the grasp, IK for the pre-grasp :data:`APPROACH_DISTANCE` back
along the approach, a planned motion current -> pre-grasp, the straight approach; then the
**slide**: the drawer held, the end effector moved straight along the drawer's axis (out of the
cabinet by the drawer's ``pull`` to open, back in to the closed pose to close) by the toolkit's
Cartesian motion (:meth:`workers.manip.arm.Arm.cartesian`: IK waypoints seeded from the previous
one, tight tolerances, no restarts, joint jumps capped), so the drawer stays on its straight line along its slot and never
touches the cabinet; release the drawer where it is; a Cartesian retreat back along the approach.
Trajectory: segment 1 (hand empty) current -> pre-grasp -> grasp, segment 2 (drawer held) the
slide, segment 3 (hand empty) the retreat. Successors, all with the robot at the end of the
retreat and the drawer where it was released:

- open ``found``: the can revealed standing on the drawer (``scene.revealed_can_pose``), flag
  ``hidden:can`` false; the candidate is refused if the can there would touch anything (the robot
  included);
- open ``empty`` (belief ``prior`` only): the can still hidden where it was;
- close ``ok``: the drawer back in its slot.

**pick(can, drawer)** — the pick generator of :mod:`workers.manip.pick_place` (grasp families, IK, an
OMPL approach, a straight lift), renamed to this domain's action and outcome ``ok``. Its
``(obstructs ...)`` failure facts are dropped: find-the-can has no open predicates (nothing in its
abstract model can clear an obstruction), so failures carry reasons only.

Every trajectory is checked at the validator's resolution
(:data:`workers.manip.arm.FINE_RESOLUTION`). Measured (seed-jittered layouts, 20 job seeds
each): every job refined on its first try; about 0.03-0.08 s per open or close and 0.03-0.3 s
per pick.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np

from common.concrete_state import ConcreteState, HeldObject, Pose
from common.pick_place import PickPlaceParams, Region
from common.refinement import ActionConcretization, ActionRef, Segment
from common.scene import Box
from domains.find_the_can import model
from domains.find_the_can.scene import Layout, drawer_body, hidden_flag, revealed_can_pose
from workers.collision import bodies_penetrated
from workers.concretize import Failure
from workers.manip import pick_place
from workers.manip.arm import Arm
from workers.manip.pick_place import toolkit_action, toolkit_candidates
from workers.manip.poses import multiply, quaternion_from_axes, shifted
from workers.refiner import ActionRefiner, Outcomes, RefineContext, concretization
from workers.world import World, grasp_from_poses, set_state

PULL_DIRECTION = (-1.0, 0.0, 0.0)
"""World direction in which drawers open (the cabinet faces the robot, which looks along +x)."""
APPROACH_DISTANCE = 0.06
"""Metres between a lip pre-grasp and the grasp (along the approach), and of the retreat after
the release (back along it)."""
LIP_PITCH = math.radians(50.0)
"""How far below horizontal a lip grasp's approach points (see :func:`lip_grasp`)."""
LIP_RISE = 0.008
"""Height of a lip grasp's point above the lip's mid-thickness: with the tilted hand, it keeps the
upper finger's tip clear of the lip's top."""
LIP_DEPTH = (0.015, 0.025)
"""Range of the distance from the lip's front edge to the grasp point between the fingertips."""
LIP_LATERAL = 0.06
"""Largest sideways offset of a lip grasp from the drawer's centre line (m)."""
MAX_RETREAT_JUMP = 1.0
"""The same for the retreat, with the hand empty: the joint motion between waypoints is checked
for collisions anyway, so a wrist turning near a joint limit is allowed, within reason."""


@dataclass(frozen=True)
class LipGrasp:
    """A grasp of a drawer's lip: ``family`` (``fingers_up``: the hand's finger axis points up and
    back, or ``fingers_down``), the end effector's world pose at the grasp and the approach
    direction (unit, world frame: into the cabinet and down by :data:`LIP_PITCH`)."""

    family: str
    ee: Pose
    approach: tuple[float, float, float]


def lip_grasp(drawer_pose: Pose, half: Sequence[float], family: str, lateral: float,
              depth: float, pitch: float = LIP_PITCH) -> LipGrasp:
    """The grasp of the lip of a drawer at ``drawer_pose`` (half extents ``half``): the point
    between the fingertips ``depth`` behind the front edge, ``lateral`` to the side,
    :data:`LIP_RISE` above mid-thickness; approach tilted down by ``pitch``.

    Why tilted: the Panda points its hand horizontally forward only from 0.4 m above its base up
    (lower, the wrist needs joint 5 at its limit); tilted down by 50 degrees it reaches the lips
    at any distance from 0.3 m to 0.85 m and from 0.15 m up. The lip still passes between the
    fingers (8 cm apart, the lip 3 cm thick): the finger below stays in front of the edge."""
    into = tuple(-c for c in PULL_DIRECTION)
    c, s = math.cos(pitch), math.sin(pitch)
    approach = (c * into[0], c * into[1], -s)
    up = (s * into[0], s * into[1], c)
    y_axis = up if family == "fingers_up" else tuple(-v for v in up)
    x_axis = tuple(np.cross(y_axis, approach))
    x, y, z = drawer_pose.position
    position = (x - half[0] * into[0] + depth * into[0] + lateral * -into[1],
                y - half[0] * into[1] + depth * into[1] + lateral * into[0],
                z + LIP_RISE)
    return LipGrasp(family, Pose(position, quaternion_from_axes(x_axis, y_axis, approach)),
                    approach)


def lip_grasps(drawer_pose: Pose, half: Sequence[float], rng: random.Random
               ) -> Iterator[LipGrasp]:
    """The lip-grasp generator: both families on the centre line, then both at a random side
    offset (the :data:`~domains.find_the_can.model.OPEN_DOMAIN_SIZE` counted ones), then random
    grasps forever. Depths are drawn in :data:`LIP_DEPTH`."""
    families = ["fingers_up", "fingers_down"]
    rng.shuffle(families)
    lateral = min(LIP_LATERAL, half[1] - 0.05)
    side = rng.uniform(-lateral, lateral)
    for offset in (0.0, side):
        for family in families:
            yield lip_grasp(drawer_pose, half, family, offset, rng.uniform(*LIP_DEPTH))
    while True:
        yield lip_grasp(drawer_pose, half, rng.choice(families), rng.uniform(-lateral, lateral),
                        rng.uniform(*LIP_DEPTH))


# -- the machinery --------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Setting:
    """One problem's arm and layout, and the pick refiner of the manipulation toolkit."""

    arm: Arm
    layout: Layout
    pick: ActionRefiner


# -- open and close -------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Slide:
    """A drawer slid by the robot: the trajectory (approach, slide with the drawer held, retreat),
    where the drawer was released, the robot's final configuration, and the values chosen."""

    segments: tuple[Segment, ...]
    released: Pose
    q_end: tuple[float, ...]
    values: tuple[tuple[str, Any], ...]


def _try_slide(setting: _Setting, state: ConcreteState, body: str, grasp: LipGrasp,
               direction: Sequence[float], distance: float, rng: random.Random,
               ctx: RefineContext) -> _Slide | Failure:
    """Grasp drawer ``body``'s lip with ``grasp``, slide it straight by ``distance`` along
    ``direction``, release it, retreat (see the module docstring)."""
    arm = setting.arm
    drawer_pose = state.object_pose(body)
    q0 = arm.vector(state)
    free = arm.checker(state)
    ik = arm.ik(grasp.ee, free, rng, ctx, q0)
    if not ik.solved:
        return Failure((), f"{grasp.family} lip grasp {ik.status}")
    q_grasp = ik.config
    back = tuple(-c for c in grasp.approach)
    pre = arm.ik(shifted(grasp.ee, back, APPROACH_DISTANCE), free, rng, ctx, q_grasp, attempts=2)
    if not pre.solved or not arm.straight(pre.config, q_grasp, free):
        return Failure((), f"{grasp.family} approach to the lip blocked or unreachable")
    q_pre = pre.config
    path = arm.plan(q0, q_pre, free, rng, ctx)
    if path is None:
        return Failure((), "no motion to the lip's pre-grasp")
    # The grasp as it is: the drawer's pose in the end effector's frame at the grasp.
    held = HeldObject(body, grasp_from_poses(arm.ee_at(q_grasp), drawer_pose))
    others = tuple((n, pose) for n, pose in state.objects if n != body)
    holding = ConcreteState(arm.config(q_grasp), others, held, state.flags)
    slide = arm.cartesian(arm.checker(holding), q_grasp, direction, distance, rng, ctx)
    if isinstance(slide, str):
        return Failure((), f"cannot slide {body} straight ({slide})")
    q_out = slide[-1]
    released = multiply(arm.ee_at(q_out), held.grasp)
    after = ConcreteState(arm.config(q_out), others + ((body, released),), None, state.flags)
    retreat = arm.cartesian(arm.checker(after), q_out, back, APPROACH_DISTANCE, rng, ctx,
                            max_jump=MAX_RETREAT_JUMP)
    if isinstance(retreat, str):
        return Failure((), f"cannot retreat from {body} ({retreat})")
    segments = (Segment(tuple(path) + (q_grasp,), None), Segment(slide, held),
                Segment(retreat, None))
    values = (("grasp_family", grasp.family), ("lip_grasp", tuple(held.grasp.to_list())))
    return _Slide(segments, released, retreat[-1], values)


def _slides(setting: _Setting, state: ConcreteState, drawer: str, target_x: float,
            ctx: RefineContext) -> Iterator[tuple[str, _Slide | Failure]]:
    """Slide candidates moving ``drawer`` to ``x = target_x`` (its body name with each)."""
    body = drawer_body(drawer)
    if state.held is not None:
        yield body, Failure((), f"the hand holds {state.held.name}")
        return
    try:
        drawer_pose = state.object_pose(body)
    except KeyError:
        yield body, Failure((), f"{body} has no free pose")
        return
    shape = setting.arm.world.scene.body(body).shape
    assert isinstance(shape, Box)
    offset = target_x - drawer_pose.position[0]
    direction = tuple(math.copysign(1.0, offset) * -c for c in PULL_DIRECTION)
    rng = random.Random(ctx.seed)
    for grasp in lip_grasps(drawer_pose, shape.half_extents, rng):
        if ctx.expired():
            return
        yield body, _try_slide(setting, state, body, grasp, direction, abs(offset), rng, ctx)


def _generate_open(setting: _Setting, state: ConcreteState, action: ActionRef,
                   expected: Outcomes,
                   ctx: RefineContext) -> Iterator[ActionConcretization | Failure]:
    drawer, can, _ = model.open_args(action)
    target_x = setting.layout.open_drawer_pose(drawer).position[0]
    for body, slide in _slides(setting, state, drawer, target_x, ctx):
        if isinstance(slide, Failure):
            yield slide
            continue
        robot = setting.arm.config(slide.q_end)
        objects = tuple((n, pose) for n, pose in state.objects if n != body)
        objects += ((body, slide.released),)
        can_pose = revealed_can_pose(setting.layout, slide.released)
        set_state(setting.arm.world, ConcreteState(robot, objects, None, state.flags))
        hit = bodies_penetrated(setting.arm.world, can, can_pose, robot=True)
        if hit:
            yield Failure((), f"the can found in {body} would touch {', '.join(hit)}")
            continue
        flag = hidden_flag(can)
        revealed = tuple((n, v) for n, v in state.flags if n != flag) + ((flag, False),)
        found_objects = tuple((n, pose) for n, pose in objects if n != can) + ((can, can_pose),)
        successors = {
            "found": ConcreteState(robot, found_objects, None, revealed),
            "empty": ConcreteState(robot, objects, None, state.flags),
        }
        values = slide.values + ((f"{body}_pose", tuple(slide.released.to_list())),)
        yield concretization(action, values, slide.segments, successors, expected)


def _generate_close(setting: _Setting, state: ConcreteState, action: ActionRef,
                    expected: Outcomes,
                    ctx: RefineContext) -> Iterator[ActionConcretization | Failure]:
    (drawer,) = model.close_args(action)
    target_x = setting.layout.closed_drawer_pose(drawer).position[0]
    for body, slide in _slides(setting, state, drawer, target_x, ctx):
        if isinstance(slide, Failure):
            yield slide
            continue
        objects = tuple((n, pose) for n, pose in state.objects if n != body)
        objects += ((body, slide.released),)
        successor = ConcreteState(setting.arm.config(slide.q_end), objects, None, state.flags)
        values = slide.values + ((f"{body}_pose", tuple(slide.released.to_list())),)
        yield concretization(action, values, slide.segments, {"ok": successor}, expected)


# -- pick -----------------------------------------------------------------------------------------


def _generate_pick(setting: _Setting, state: ConcreteState, action: ActionRef,
                   expected: Outcomes,
                   ctx: RefineContext) -> Iterator[ActionConcretization | Failure]:
    can, _ = model.pick_args(action)
    if state.flag(hidden_flag(can)):
        yield Failure((), f"{can} has not been found")
        return
    for candidate in toolkit_candidates(setting.pick, toolkit_action("pick", can), state, ctx):
        if isinstance(candidate, Failure):
            yield candidate
            continue
        successor = candidate.outcome("ok").state
        yield concretization(action, candidate.values, candidate.segments, {"ok": successor},
                             expected)


# -- the library ----------------------------------------------------------------------------------


def make_refiners(world: World, params: Mapping[str, Any]) -> dict[str, ActionRefiner]:
    """The open, close and pick refiners for ``world`` with the instance's ``refiner_params``."""
    layout = Layout.from_plain(params["layout"])
    # Only pick is used; pick-and-place wants a placement region all the same.
    unused = Region("unused", (0.0, 0.0), (0.0, 0.0), 0.0)
    pick_params = PickPlaceParams(regions=(unused,), default_region="unused")
    pick = pick_place.make_refiners(world, pick_params.to_plain())["pick"]
    setting = _Setting(Arm.of(world), layout, pick)
    return {
        "open": ActionRefiner("open", partial(_generate_open, setting)),
        "close": ActionRefiner("close", partial(_generate_close, setting)),
        "pick": ActionRefiner("pick", partial(_generate_pick, setting)),
    }
