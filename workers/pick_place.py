"""Geometric refiners for pick and place with a fixed (or mobile, base held still) Panda.

The abstract side (schemas, argument roles, outcomes, domain sizes, parameters) is
:mod:`common.pick_place`; this module turns a ground ``pick(can, grasp, traj)`` or
``place(can, pose, traj)`` into motions, in the world cached for the problem.

**pick** — for each grasp sample (the 12 families of ``common.pick_place.GRASP_FAMILIES``, each
jittered, in a shuffled order; then fresh random ones): the end-effector pose of the grasp, IK for
it and for the pre-grasp pose ``approach_distance`` back along the approach axis, a planned motion
from the current configuration to the pre-grasp, the straight approach (the gripper path) to the
grasp, then a straight lift by ``lift_height`` with the can held. Trajectory: segment 1 (empty
gripper) current -> pre-grasp -> grasp, segment 2 (can held) grasp -> lifted. Successors: ``ok``
holds the can with the grasp measured at the grasp configuration; ``crushed`` (delicate cans)
the same and flag ``crushed:<can>`` true.

**place** — for each placement sample (uniform in the pose's region, random yaw, the can free of
every other body there, ``place_clearance`` above the surface): IK for the end-effector pose that
puts the held can there and for the pose ``approach_distance`` above it, a planned motion (can
held) to the pose above, the straight descent; release; a straight retreat back up with the
gripper empty. Successor ``ok``: the can free at the pose it was released at.

Every final trajectory is checked at :data:`FINE_RESOLUTION` (0.01 rad per joint), the
resolution ``stamp validate`` replays at, after planning at the coarser default.

**Failure facts.** When a candidate fails because a configuration or motion is in collision, the
refiner plans the same motion again with every free movable body ignored, and reports
``(obstructs <traj> <body>)`` for the movable bodies that relaxed motion runs into (the target
can of a pick excluded); an infeasibility that no movable body explains (unreachable, fixed
obstacles in the way) is a failure with no facts.
"""

from __future__ import annotations

import itertools
import logging
import math
import random
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet as p

from common import pick_place as spec
from common.concrete_state import ConcreteState, HeldObject, Pose
from common.pick_place import PickPlaceParams, Region
from common.refinement import (
    ActionConcretization,
    ActionRef,
    GroundOutcome,
    Segment,
)
from common.scene import Cylinder
from workers.collision import CollisionChecker, bodies_penetrated
from workers.concretize import Failure
from workers.ik import IKResult, solve_ik
from workers.motion import default_resolution, interpolate, motion_is_valid, plan_motion
from workers.refiner import ActionRefiner, RefineContext, concretization
from workers.world import World, ee_pose, grasp_from_poses, set_config, set_state

log = logging.getLogger(__name__)

FINE_RESOLUTION = 0.01
"""Radians per joint step (metres per base-translation step: half of it) at which final
trajectories are checked: the validator's resolution."""
IK_TIME = 0.3
"""Seconds for one IK call (capped by the deadline)."""
IK_ATTEMPTS = 8
"""Random restarts of one IK call."""
PLACEMENT_TRIES = 60
"""Placement poses drawn (and rejected if occupied) before a place candidate gives up."""
TOP_GRASP_DEPTH = 0.025
"""How far below a can's top the fingertip centre goes in a top grasp (m)."""
SIDE_GRASP_MIN_HEIGHT = 0.07
"""Lowest height above a can's bottom for a side grasp (the hand is 7 cm thick and the wrist
behind it thicker)."""
JITTER = math.radians(10.0)
"""Largest random change of a grasp family's angle."""


# -- small pose algebra ---------------------------------------------------------------------------


def _multiply(a: Pose, b: Pose) -> Pose:
    pos, orn = p.multiplyTransforms(a.position, a.orientation, b.position, b.orientation)
    return Pose(pos, orn)


def _invert(a: Pose) -> Pose:
    pos, orn = p.invertTransform(a.position, a.orientation)
    return Pose(pos, orn)


def quaternion_from_axes(x: Sequence[float], y: Sequence[float], z: Sequence[float]):
    """Quaternion (x, y, z, w) of the rotation whose columns are the unit axes ``x, y, z``."""
    m = np.column_stack([x, y, z]).astype(float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = (s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s)
    norm = math.sqrt(sum(c * c for c in q))
    return tuple(float(c / norm) for c in q)


# -- generators -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class GraspSample:
    """A grasp to try: its family (``top`` / ``side``), the end-effector's world pose at the
    grasp, and the approach direction (unit vector, world frame, gripper towards the can)."""

    family: str
    ee: Pose
    approach: tuple[float, float, float]


def top_grasp(can: Pose, cylinder: Cylinder, yaw: float) -> GraspSample:
    """Gripper pointing down over the can, fingers closing across it at heading ``yaw``."""
    x = (math.cos(yaw), math.sin(yaw), 0.0)
    z = (0.0, 0.0, -1.0)
    y = tuple(np.cross(z, x))
    cx, cy, cz = can.position
    depth = min(TOP_GRASP_DEPTH, cylinder.height / 2)
    ee = Pose((cx, cy, cz + cylinder.height / 2 - depth), quaternion_from_axes(x, y, z))
    return GraspSample("top", ee, z)


def side_grasp(can: Pose, cylinder: Cylinder, direction: float) -> GraspSample:
    """Gripper horizontal, approaching the can's axis along heading ``direction``."""
    z = (math.cos(direction), math.sin(direction), 0.0)
    x = (0.0, 0.0, 1.0)
    y = tuple(np.cross(z, x))
    cx, cy, cz = can.position
    bottom = cz - cylinder.height / 2
    height = min(max(cz, bottom + SIDE_GRASP_MIN_HEIGHT), bottom + cylinder.height - 0.01)
    return GraspSample("side", Pose((cx, cy, height), quaternion_from_axes(x, y, z)), z)


def grasp_samples(
    can: Pose, cylinder: Cylinder, robot_xy: Sequence[float], rng: random.Random
) -> Iterator[GraspSample]:
    """The grasp generator: every family once (jittered), then random grasps forever.

    Families come in the order they most often work in: the four top grasps (shuffled), then
    side grasps by how far their heading turns from the direction robot -> can.
    """
    heading = math.atan2(can.position[1] - robot_xy[1], can.position[0] - robot_xy[0])
    tops = [("top", k * math.pi / 2) for k in range(4)]
    rng.shuffle(tops)
    # Side grasps by how far they turn from the robot's side (measured: the Panda reaches a can
    # on the table from the front and at 45 degrees, rarely at 90, never from behind).
    sides = []
    for turn in (0, 1, 2, 3):
        ring = [("side", heading + s * turn * math.pi / 4) for s in ((1,) if turn == 0 else (1, -1))]
        rng.shuffle(ring)
        sides += ring
    sides.append(("side", heading + math.pi))
    families = tops + sides
    assert len(families) == spec.GRASP_FAMILIES
    for family, angle in families:
        angle += rng.uniform(-JITTER, JITTER)
        yield top_grasp(can, cylinder, angle) if family == "top" else side_grasp(
            can, cylinder, angle
        )
    while True:
        if rng.random() < 0.5:
            yield top_grasp(can, cylinder, rng.uniform(-math.pi, math.pi))
        else:
            yield side_grasp(can, cylinder, heading + rng.uniform(-math.pi / 2, math.pi / 2))


def placement_samples(
    region: Region, cylinder: Cylinder, clearance: float, rng: random.Random
) -> Iterator[Pose]:
    """Upright can poses, centre uniform in ``region`` shrunk by the can's radius, random yaw,
    bottom ``clearance`` above the surface (forever; the caller rejects occupied ones)."""
    r = cylinder.radius + 0.005
    (x0, y0), (x1, y1) = region.low, region.high
    if x1 - x0 <= 2 * r or y1 - y0 <= 2 * r:
        return
    z = region.z + cylinder.height / 2 + clearance
    while True:
        yaw = rng.uniform(-math.pi, math.pi)
        yield Pose(
            (rng.uniform(x0 + r, x1 - r), rng.uniform(y0 + r, y1 - r), z),
            (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)),
        )


# -- the machinery shared by both actions ---------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Setting:
    """One problem's world, parameters and the resolutions motions are planned and checked at."""

    world: World
    params: PickPlaceParams
    resolution: tuple[float, ...]
    fine: tuple[float, ...]

    @property
    def limits(self):
        return self.world.robot.limits

    def vector(self, state: ConcreteState) -> tuple[float, ...]:
        return self.world.scene.robot.vector_from_config(state.robot)

    def config(self, q: Sequence[float]):
        return self.world.scene.robot.config_from_vector(tuple(q))

    def base(self, q: Sequence[float]) -> tuple[float, ...]:
        return tuple(q[: self.world.robot.spec.base_dims])


def _checker(setting: _Setting, state: ConcreteState, ignore: Sequence[str] = ()):
    """Load ``state`` and return a checker with its attachment in force."""
    set_state(setting.world, state)
    return CollisionChecker(setting.world, state.held, ignore=ignore)


def _ik(setting: _Setting, target: Pose, checker: CollisionChecker, rng: random.Random,
        ctx: RefineContext, start: Sequence[float], attempts: int = IK_ATTEMPTS) -> IKResult:
    """IK for ``target`` from ``start`` (base kept), within :data:`IK_TIME` and the deadline."""
    return solve_ik(
        setting.world,
        target,
        is_valid=checker.is_valid,
        max_time=min(IK_TIME, ctx.remaining()),
        seed=rng.randrange(2**31),
        base=setting.base(start),
        start=start,
        max_attempts=attempts,
    )


def _free_movables(state: ConcreteState) -> list[str]:
    return [name for name, _ in state.objects]


def _blockers(
    setting: _Setting,
    state: ConcreteState,
    q_from: Sequence[float],
    goal: Pose | Sequence[float],
    rng: random.Random,
    ctx: RefineContext,
    exclude: Sequence[str] = (),
) -> tuple[str, ...]:
    """Movable bodies in the way of the motion from ``q_from`` to ``goal`` (a configuration, or
    an end-effector pose reached by IK), found by planning with every free movable ignored."""
    movables = _free_movables(state)
    relaxed = _checker(setting, state, ignore=movables)
    if isinstance(goal, Pose):
        ik = _ik(setting, goal, relaxed, rng, ctx, q_from)
        if not ik.solved:
            return ()
        q_goal = ik.config
    else:
        q_goal = tuple(goal)
    plan = plan_motion(
        q_from, q_goal, relaxed.is_valid, setting.limits, max_time=max(ctx.motion_budget(), 1e-3),
        seed=rng.randrange(2**31), resolution=setting.resolution,
    )
    if not plan.solved:
        return ()
    strict = CollisionChecker(setting.world, state.held)
    hit: dict[str, None] = {}
    for q in interpolate(plan.path, setting.resolution):
        for name in sorted(strict.colliding_bodies(q)):
            hit[name] = None
    return tuple(n for n in hit if n in movables and n not in exclude)


def _obstruction(traj: str, bodies: Sequence[str], reason: str) -> Failure:
    facts = tuple(spec.OBSTRUCTS.format(traj=traj, body=b) for b in bodies)
    blocked = f" (blocked by {', '.join(bodies)})" if bodies else ""
    return Failure(facts, reason + blocked)


def _straight_is_valid(setting: _Setting, a, b, checker) -> bool:
    return motion_is_valid(a, b, checker.is_valid, setting.fine)


def _fine_path_is_valid(setting: _Setting, path, checker) -> bool:
    return checker.is_valid(path[0]) and all(
        _straight_is_valid(setting, a, b, checker) for a, b in itertools.pairwise(path)
    )


def _plan(setting: _Setting, q_from, q_to, checker, rng, ctx: RefineContext):
    """A planned path valid at the fine resolution, or ``None``."""
    budget = ctx.motion_budget()
    if budget <= 0:
        return None
    plan = plan_motion(
        q_from, q_to, checker.is_valid, setting.limits, max_time=budget,
        seed=rng.randrange(2**31), resolution=setting.resolution,
    )
    if not plan.solved or not _fine_path_is_valid(setting, plan.path, checker):
        return None
    return plan.path


def _cylinder(setting: _Setting, can: str) -> Cylinder:
    shape = setting.world.scene.body(can).shape
    if not isinstance(shape, Cylinder):
        raise TypeError(f"{can} is not a cylinder (a can)")
    return shape


# -- pick -----------------------------------------------------------------------------------------


def _pick_successors(setting: _Setting, state: ConcreteState, q_end,
                     held: HeldObject) -> dict[str, ConcreteState]:
    """Successor of each pick outcome: ``ok`` holds the can, ``crushed`` also sets its flag."""
    robot = setting.config(q_end)
    objects = tuple((n, pose) for n, pose in state.objects if n != held.name)
    crushed_flag = spec.CRUSHED_FLAG.format(can=held.name)
    flags = tuple((n, v) for n, v in state.flags if n != crushed_flag) + ((crushed_flag, True),)
    return {
        "ok": ConcreteState(robot, objects, held, state.flags),
        "crushed": ConcreteState(robot, objects, held, flags),
    }


Attempt = tuple[tuple[Segment, ...], tuple[tuple[str, Any], ...], dict[str, ConcreteState]]
"""A successful candidate before packaging: segments, values, successor by outcome name."""


def _concretization(action, expected, found) -> ActionConcretization:
    """The concretization of ``action`` from a successful try: its segments and values, and the
    successor state of every abstract outcome in ``expected``."""
    segments, values, successors = found
    return concretization(action, values, segments, successors, expected)


def _try_pick(setting: _Setting, state: ConcreteState, action: ActionRef, role: dict[str, str],
              grasp: GraspSample, rng: random.Random, ctx: RefineContext) -> Attempt | Failure:
    """One pick candidate for ``grasp`` (see the module docstring)."""
    can, traj = role["can"], role["traj"]
    params = setting.params
    q0 = setting.vector(state)
    can_pose = state.object_pose(can)
    free = _checker(setting, state)
    ik = _ik(setting, grasp.ee, free, rng, ctx, q0)
    if not ik.solved:
        if ik.status == "in_collision":
            bodies = _blockers(setting, state, q0, grasp.ee, rng, ctx, exclude=(can,))
            return _obstruction(traj, bodies, f"{grasp.family} grasp configuration in collision")
        return Failure((), f"{grasp.family} grasp {ik.status}")
    q_grasp = ik.config
    back = tuple(-params.approach_distance * a for a in grasp.approach)
    pre_pose = Pose(tuple(c + d for c, d in zip(grasp.ee.position, back)), grasp.ee.orientation)
    pre = _ik(setting, pre_pose, free, rng, ctx, q_grasp, attempts=2)
    if not pre.solved or not _straight_is_valid(setting, pre.config, q_grasp, free):
        bodies = _blockers(setting, state, q0, q_grasp, rng, ctx, exclude=(can,))
        return _obstruction(traj, bodies, f"{grasp.family} approach blocked or unreachable")
    q_pre = pre.config
    path = _plan(setting, q0, q_pre, free, rng, ctx)
    if path is None:
        bodies = _blockers(setting, state, q0, q_pre, rng, ctx, exclude=(can,))
        return _obstruction(traj, bodies, "no motion to the pre-grasp")
    # The grasp as it is: the can's pose in the end effector's frame at the grasp configuration.
    set_config(setting.world, q_grasp)
    ee = ee_pose(setting.world)
    held = HeldObject(can, grasp_from_poses(ee, can_pose))
    lifted = Pose(
        (ee.position[0], ee.position[1], ee.position[2] + params.lift_height), ee.orientation
    )
    holding = ConcreteState(setting.config(q_grasp),
                            tuple((n, pose) for n, pose in state.objects if n != can),
                            held, state.flags)
    carry = _checker(setting, holding)
    lift = _ik(setting, lifted, carry, rng, ctx, q_grasp, attempts=2)
    if not lift.solved or not _straight_is_valid(setting, q_grasp, lift.config, carry):
        return Failure((), "cannot lift the can")
    q_lift = lift.config
    segments = (Segment(tuple(path) + (q_grasp,), None), Segment((q_grasp, q_lift), held))
    values = ((role["grasp"], tuple(held.grasp.to_list())), ("grasp_family", grasp.family))
    return segments, values, _pick_successors(setting, state, q_lift, held)


GraspSampler = Callable[[ActionRef, Pose, Cylinder, tuple[float, float], random.Random],
                        Iterator[GraspSample]]
"""``grasps(action, can_pose, cylinder, robot_xy, rng)``: the grasps a pick tries, in order (a
domain may restrict them by the action's symbols, e.g. a trajectory standing for a sector)."""


def default_grasps(action: ActionRef, can: Pose, cylinder: Cylinder,
                   robot_xy: tuple[float, float], rng: random.Random) -> Iterator[GraspSample]:
    """:func:`grasp_samples`, whatever the action."""
    return grasp_samples(can, cylinder, robot_xy, rng)


def _generate_pick(setting: _Setting, state: ConcreteState, action: ActionRef,
                   ctx: RefineContext, grasps: GraspSampler,
                   expected: tuple[GroundOutcome, ...]) -> Iterator[ActionConcretization | Failure]:
    role = spec.PICK.bind(action)
    can = role["can"]
    if state.held is not None:
        yield Failure((), f"the hand holds {state.held.name}")
        return
    try:
        can_pose = state.object_pose(can)
    except KeyError:
        yield Failure((), f"{can} has no free pose")
        return
    cylinder = _cylinder(setting, can)
    rng = random.Random(ctx.seed)
    base_xy = _robot_xy(setting, state)
    for grasp in grasps(action, can_pose, cylinder, base_xy, rng):
        if ctx.expired():
            return
        found = _try_pick(setting, state, action, role, grasp, rng, ctx)
        if isinstance(found, Failure):
            yield found
            continue
        yield _concretization(action, expected, found)


def _robot_xy(setting: _Setting, state: ConcreteState) -> tuple[float, float]:
    base = state.robot.base or setting.world.scene.robot.base_pose
    return base.position[0], base.position[1]


# -- place ----------------------------------------------------------------------------------------


def _occupants(setting: _Setting, can: str, pose: Pose, state: ConcreteState) -> list[str]:
    """Bodies (other than the can and the robot) the can would penetrate at ``pose``."""
    return bodies_penetrated(setting.world, can, pose)


def _try_place(setting: _Setting, state: ConcreteState, action: ActionRef, role: dict[str, str],
               placement: Pose, rng: random.Random, ctx: RefineContext) -> Attempt | Failure:
    """One place candidate for ``placement`` (see the module docstring)."""
    can, traj = role["can"], role["traj"]
    params = setting.params
    held = state.held
    assert held is not None
    q0 = setting.vector(state)
    carry = _checker(setting, state)
    ee_target = _multiply(placement, _invert(held.grasp))
    ik = _ik(setting, ee_target, carry, rng, ctx, q0)
    if not ik.solved:
        if ik.status == "in_collision":
            bodies = _blockers(setting, state, q0, ee_target, rng, ctx)
            return _obstruction(traj, bodies, "placing configuration in collision")
        return Failure((), f"placement {ik.status}")
    q_place = ik.config
    above_pose = Pose(
        (ee_target.position[0], ee_target.position[1],
         ee_target.position[2] + params.approach_distance),
        ee_target.orientation,
    )
    above = _ik(setting, above_pose, carry, rng, ctx, q_place, attempts=2)
    if not above.solved or not _straight_is_valid(setting, above.config, q_place, carry):
        bodies = _blockers(setting, state, q0, q_place, rng, ctx)
        return _obstruction(traj, bodies, "descent to the placement blocked or unreachable")
    q_above = above.config
    path = _plan(setting, q0, q_above, carry, rng, ctx)
    if path is None:
        bodies = _blockers(setting, state, q0, q_above, rng, ctx)
        return _obstruction(traj, bodies, "no motion above the placement")
    # Release where the can really is at the placing configuration.
    set_config(setting.world, q_place)
    released = _multiply(ee_pose(setting.world), held.grasp)
    after = ConcreteState(setting.config(q_place), state.objects + ((can, released),), None,
                          state.flags)
    free = _checker(setting, after)
    if not _straight_is_valid(setting, q_place, q_above, free):
        return Failure((), "cannot retreat from the placement")
    segments = (Segment(tuple(path) + (q_place,), held), Segment((q_place, q_above), None))
    values = ((role["pose"], tuple(released.to_list())),)
    successor = ConcreteState(setting.config(q_above), after.objects, None, state.flags)
    return segments, values, {"ok": successor}


def _generate_place(setting: _Setting, state: ConcreteState, action: ActionRef,
                    ctx: RefineContext,
                    expected: tuple[GroundOutcome, ...]) -> Iterator[ActionConcretization | Failure]:
    role = spec.PLACE.bind(action)
    can = role["can"]
    if state.held is None or state.held.name != can:
        yield Failure((), f"the hand does not hold {can}")
        return
    region = setting.params.region_for_pose(role["pose"])
    cylinder = _cylinder(setting, can)
    rng = random.Random(ctx.seed)
    samples = placement_samples(region, cylinder, setting.params.place_clearance, rng)
    while not ctx.expired():
        occupied: dict[str, int] = {}
        placement = None
        set_state(setting.world, state)
        for _, pose in zip(range(PLACEMENT_TRIES), samples):
            hit = _occupants(setting, can, pose, state)
            if not hit:
                placement = pose
                break
            for name in hit:
                occupied[name] = occupied.get(name, 0) + 1
        if placement is None:
            movables = set(_free_movables(state))
            bodies = sorted((n for n in occupied if n in movables), key=lambda n: -occupied[n])
            yield _obstruction(role["traj"], bodies, f"no free placement in {region.name}")
            continue
        found = _try_place(setting, state, action, role, placement, rng, ctx)
        if isinstance(found, Failure):
            yield found
            continue
        yield _concretization(action, expected, found)


# -- the library ----------------------------------------------------------------------------------


def make_refiners(world: World, params: Mapping[str, Any], *,
                  grasps: GraspSampler = default_grasps) -> dict[str, ActionRefiner]:
    """The pick and place refiners for ``world``, with :class:`PickPlaceParams` ``params``; a
    domain built on them may pass its own pick ``grasps``. Outcome names they know: pick ``ok``
    and ``crushed`` (the can held, and flagged crushed), place ``ok``."""
    pp = PickPlaceParams.from_plain(params)
    robot = world.robot.spec
    resolution = default_resolution(robot.base_dims, len(robot.active_joints))
    fine = tuple(r * FINE_RESOLUTION / max(resolution) for r in resolution)
    setting = _Setting(world, pp, resolution, fine)

    def pick(state, action, outcomes, ctx):
        return _generate_pick(setting, state, action, ctx, grasps, outcomes)

    def place(state, action, outcomes, ctx):
        return _generate_place(setting, state, action, ctx, outcomes)

    return {"pick": ActionRefiner("pick", pick), "place": ActionRefiner("place", place)}
