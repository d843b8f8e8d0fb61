"""The pick and place refiners, for any object a grasp generator knows (cylinders, boxes).

The abstract side (schemas, argument roles, outcomes, domain sizes, parameters) is
:mod:`common.pick_place`; this module turns a ground ``pick(obj, grasp, traj)`` or
``place(obj, pose, traj)`` into motions, in the world cached for the problem, with the
toolkit's :class:`~workers.manip.arm.Arm`.

Objects resting on the one picked (glasses on a tray, ``ConcreteState.resting``) ride along
while it is held (collision-checked with it, placements refused where they would penetrate
something) and are free again where it is put down.

**pick** — for each grasp the ``grasps`` hook yields (default :func:`.grasps.default_grasps`):
IK for the grasp and for the pre-grasp pose ``approach_distance`` back along the approach, a
planned motion from the current configuration to the pre-grasp, the straight approach to the
grasp, then a straight lift by ``lift_height`` with the object held. Trajectory: segment 1
(empty gripper) current -> pre-grasp -> grasp, segment 2 (object held) grasp -> lifted.
Successors: ``ok`` holds the object with the grasp measured at the grasp configuration;
``crushed`` (delicate cans) the same and flag ``crushed:<obj>`` true.

**place** — for each placement the ``placements`` hook yields (default: anywhere in the pose
symbol's region, :func:`.placements.region_placements`), skipping those where the object would
penetrate another body: IK for the end-effector pose that puts the held object there and for the
pose ``approach_distance`` above it, a planned motion (object held) to the pose above, the
straight descent; release; a straight retreat back up with the gripper empty; with
``return_home``, a planned motion on to the home configuration (so every place of a domain ends
in the same configuration and equal nodes merge). Successor ``ok``: the object free where it was
released, or, with a ``snap`` hook, exactly at the pose the hook gives for the action and the
placement sample (the target the sample aims at) when the release is within :data:`SNAP_POSITION_TOL` and :data:`SNAP_ANGLE_TOL` of it (a
candidate further off is refused), so that the states after placing at a target are equal
whichever placement sample got there, and merge. With a ``rests_on`` hook naming a movable
body for the action, the object rests on it from then on, at its pose in that body's frame.

**Failure facts.** When a candidate fails because a configuration or motion is in collision, the
refiner plans the same motion again with every free movable body ignored, and reports
``(obstructs <traj> <body>)`` for the movable bodies that relaxed motion runs into (the target
of a pick excluded); an infeasibility that no movable body explains (unreachable, fixed obstacles
in the way) is a failure with no facts.
"""

from __future__ import annotations

import logging
import random
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from common import pick_place as spec
from common.concrete_state import ConcreteState, HeldObject, Pose
from common.pick_place import PickPlaceParams
from common.refinement import ActionConcretization, ActionRef, GroundOutcome, Segment
from common.scene import Shape
from workers.collision import bodies_penetrated
from workers.concretize import Failure
from workers.ik import pose_error
from workers.manip.arm import FINE_RESOLUTION, Arm
from workers.manip.grasps import GraspSample, GraspSampler, default_grasps
from workers.manip.placements import region_placements
from workers.manip.poses import invert, multiply, shifted
from workers.refiner import ActionRefiner, RefineContext, concretization
from workers.world import World, grasp_from_poses, set_state

log = logging.getLogger(__name__)

__all__ = ["FINE_RESOLUTION", "PlacementSampler", "make_refiners", "toolkit_action",
           "toolkit_candidates"]

PLACEMENT_TRIES = 60
"""Placement poses drawn (and rejected if occupied) before a place candidate gives up."""
SNAP_POSITION_TOL = 8e-4
"""Metres a release may be from the placement it is snapped to (the validator allows 1 mm)."""
SNAP_ANGLE_TOL = 8e-3
"""Radians a release may be turned from the placement it is snapped to (the validator: 0.01)."""
SNAP_IK = {"position_tol": 2e-4, "orientation_tol": 2e-3}
"""IK tolerances of a snapped placement's configuration, well inside the snap tolerances."""

PlacementSampler = Callable[[ActionRef, ConcreteState, Shape, random.Random], Iterator[Pose]]
"""``placements(action, state, shape, rng)``: the object poses a place tries, in order."""
Snap = Callable[[ActionRef, Pose], Pose]
"""``snap(action, placement)``: the pose a place records its object at (module docstring)."""
Support = Callable[[ActionRef], str | None]
"""``rests_on(action)``: the movable body a place puts its object on (a glass onto a tray), so
that it rests on it from then on and moves with it; ``None``: on nothing that moves."""


@dataclass(frozen=True, eq=False)
class _Setting:
    """One problem's arm, parameters and hooks."""

    arm: Arm
    params: PickPlaceParams
    grasps: GraspSampler
    placements: PlacementSampler
    return_home: bool
    snap: Snap | None
    rests_on: Support | None = None

    @property
    def world(self) -> World:
        return self.arm.world

    def home(self, q: Sequence[float]) -> tuple[float, ...]:
        """The home configuration with the base where ``q`` has it."""
        return self.arm.base(q) + tuple(self.world.scene.robot.home)

    def shape(self, name: str) -> Shape:
        return self.world.scene.body(name).shape


def gripper_opening(world: World) -> float:
    """Distance between the open fingers: the sum of the pinned finger joints' values (m)."""
    fingers = [v for n, v in world.scene.robot.fixed_joint_values if "finger" in n]
    return float(sum(fingers))


def _obstruction(traj: str, bodies: Sequence[str], reason: str) -> Failure:
    facts = tuple(spec.OBSTRUCTS.format(traj=traj, body=b) for b in bodies)
    blocked = f" (blocked by {', '.join(bodies)})" if bodies else ""
    return Failure(facts, reason + blocked)


Attempt = tuple[tuple[Segment, ...], tuple[tuple[str, Any], ...], dict[str, ConcreteState]]
"""A successful candidate before packaging: segments, values, successor by outcome name."""


def _concretization(action, expected, found) -> ActionConcretization:
    segments, values, successors = found
    return concretization(action, values, segments, successors, expected)


def _robot_xy(setting: _Setting, state: ConcreteState) -> tuple[float, float]:
    base = state.robot.base or setting.world.scene.robot.base_pose
    return base.position[0], base.position[1]


# -- pick -----------------------------------------------------------------------------------------


def _pick_successors(setting: _Setting, state: ConcreteState, q_end,
                     held: HeldObject) -> dict[str, ConcreteState]:
    """Successor of each pick outcome: ``ok`` holds the object (what rests on it riding along),
    ``crushed`` also sets its flag."""
    ok = state.picked(held.name, held.grasp, setting.arm.config(q_end))
    crushed_flag = spec.CRUSHED_FLAG.format(can=held.name)
    flags = tuple((n, v) for n, v in state.flags if n != crushed_flag) + ((crushed_flag, True),)
    return {"ok": ok, "crushed": replace(ok, flags=flags)}


def _try_pick(setting: _Setting, state: ConcreteState, role: dict[str, str],
              grasp: GraspSample, rng: random.Random, ctx: RefineContext) -> Attempt | Failure:
    """One pick candidate for ``grasp`` (see the module docstring)."""
    arm, params = setting.arm, setting.params
    obj, traj = role["can"], role["traj"]
    q0 = arm.vector(state)
    obj_pose = state.object_pose(obj)
    free = arm.checker(state)
    ik = arm.ik(grasp.ee, free, rng, ctx, q0)
    if not ik.solved:
        if ik.status == "in_collision":
            bodies = arm.blockers(state, q0, grasp.ee, rng, ctx, exclude=(obj,))
            return _obstruction(traj, bodies, f"{grasp.family} grasp configuration in collision")
        return Failure((), f"{grasp.family} grasp {ik.status}")
    q_grasp = ik.config
    pre_pose = shifted(grasp.ee, grasp.approach, -params.approach_distance)
    pre = arm.ik(pre_pose, free, rng, ctx, q_grasp, attempts=2)
    if not pre.solved or not arm.straight(pre.config, q_grasp, free):
        bodies = arm.blockers(state, q0, q_grasp, rng, ctx, exclude=(obj,))
        return _obstruction(traj, bodies, f"{grasp.family} approach blocked or unreachable")
    q_pre = pre.config
    path = arm.plan(q0, q_pre, free, rng, ctx)
    if path is None:
        bodies = arm.blockers(state, q0, q_pre, rng, ctx, exclude=(obj,))
        return _obstruction(traj, bodies, "no motion to the pre-grasp")
    # The grasp as it is: the object's pose in the end effector's frame at the grasp.
    ee = arm.ee_at(q_grasp)
    held = HeldObject(obj, grasp_from_poses(ee, obj_pose))
    carry = arm.checker(state.picked(obj, held.grasp, arm.config(q_grasp)))
    lift = arm.ik(shifted(ee, (0.0, 0.0, 1.0), params.lift_height), carry, rng, ctx, q_grasp,
                  attempts=2)
    if not lift.solved or not arm.straight(q_grasp, lift.config, carry):
        return Failure((), f"cannot lift {obj}")
    q_lift = lift.config
    segments = (Segment(tuple(path) + (q_grasp,), None), Segment((q_grasp, q_lift), held))
    values = ((role["grasp"], tuple(held.grasp.to_list())), ("grasp_family", grasp.family))
    return segments, values, _pick_successors(setting, state, q_lift, held)


def _generate_pick(setting: _Setting, state: ConcreteState, action: ActionRef,
                   ctx: RefineContext,
                   expected: tuple[GroundOutcome, ...]) -> Iterator[ActionConcretization | Failure]:
    role = spec.PICK.bind(action)
    obj = role["can"]
    if state.held is not None:
        yield Failure((), f"the hand holds {state.held.name}")
        return
    try:
        obj_pose = state.object_pose(obj)
    except KeyError:
        yield Failure((), f"{obj} has no free pose")
        return
    rng = random.Random(ctx.seed)
    robot_xy = _robot_xy(setting, state)
    for grasp in setting.grasps(action, obj_pose, setting.shape(obj), robot_xy, rng):
        if ctx.expired():
            return
        found = _try_pick(setting, state, role, grasp, rng, ctx)
        if isinstance(found, Failure):
            yield found
            continue
        yield _concretization(action, expected, found)


# -- place ----------------------------------------------------------------------------------------


def _try_place(setting: _Setting, state: ConcreteState, action: ActionRef,
               role: dict[str, str], placement: Pose, rng: random.Random,
               ctx: RefineContext) -> Attempt | Failure:
    """One place candidate for ``placement`` (see the module docstring)."""
    arm, params = setting.arm, setting.params
    traj = role["traj"]
    held = state.held
    assert held is not None
    q0 = arm.vector(state)
    carry = arm.checker(state)
    ee_target = multiply(placement, invert(held.grasp))
    tight = SNAP_IK if setting.snap is not None else {}
    ik = arm.ik(ee_target, carry, rng, ctx, q0, **tight)
    if not ik.solved:
        if ik.status == "in_collision":
            bodies = arm.blockers(state, q0, ee_target, rng, ctx)
            return _obstruction(traj, bodies, "placing configuration in collision")
        return Failure((), f"placement {ik.status}")
    q_place = ik.config
    above_pose = shifted(ee_target, (0.0, 0.0, 1.0), params.approach_distance)
    above = arm.ik(above_pose, carry, rng, ctx, q_place, attempts=2)
    if not above.solved or not arm.straight(above.config, q_place, carry):
        bodies = arm.blockers(state, q0, q_place, rng, ctx)
        return _obstruction(traj, bodies, "descent to the placement blocked or unreachable")
    q_above = above.config
    path = arm.plan(q0, q_above, carry, rng, ctx)
    if path is None:
        bodies = arm.blockers(state, q0, q_above, rng, ctx)
        return _obstruction(traj, bodies, "no motion above the placement")
    # Release where the object really is at the placing configuration.
    released = multiply(arm.ee_at(q_place), held.grasp)
    rests = released
    if setting.snap is not None:
        rests = setting.snap(action, placement)
        dp, da = pose_error(released, rests)
        if dp > SNAP_POSITION_TOL or da > SNAP_ANGLE_TOL:
            return Failure((), f"released {dp * 1000:.1f} mm / {da:.4f} rad off the target")
    support = None if setting.rests_on is None else setting.rests_on(action)
    on = None if support is None else (support, multiply(invert(state.object_pose(support)),
                                                         rests))
    after = state.released(rests, arm.config(q_place), on)
    free = arm.checker(after)
    if not arm.straight(q_place, q_above, free):
        return Failure((), "cannot retreat from the placement")
    segments = (Segment(tuple(path) + (q_place,), held), Segment((q_place, q_above), None))
    q_end = q_above
    if setting.return_home:
        home = arm.plan(q_above, setting.home(q_above), free, rng, ctx)
        if home is None:
            return Failure((), "no motion back home from the placement")
        segments = segments[:1] + (Segment((q_place,) + home, None),)
        q_end = home[-1]
    values = ((role["pose"], tuple(rests.to_list())),)
    return segments, values, {"ok": replace(after, robot=arm.config(q_end))}


def default_placements(params: PickPlaceParams) -> PlacementSampler:
    """Anywhere in the region the action's pose symbol stands for."""

    def placements(action: ActionRef, state: ConcreteState, shape: Shape,
                   rng: random.Random) -> Iterator[Pose]:
        region = params.region_for_pose(spec.PLACE.bind(action)["pose"])
        return region_placements(region, shape, params.place_clearance, rng)

    return placements


def _generate_place(setting: _Setting, state: ConcreteState, action: ActionRef,
                    ctx: RefineContext,
                    expected: tuple[GroundOutcome, ...]) -> Iterator[ActionConcretization | Failure]:
    role = spec.PLACE.bind(action)
    obj = role["can"]
    if state.held is None or state.held.name != obj:
        yield Failure((), f"the hand does not hold {obj}")
        return
    rng = random.Random(ctx.seed)
    samples = setting.placements(action, state, setting.shape(obj), rng)
    riders = state.carried()
    moving = {obj, *(name for name, _ in riders)}
    while not ctx.expired():
        occupied: dict[str, int] = {}
        placement, drawn = None, 0
        set_state(setting.world, state)
        for _, pose in zip(range(PLACEMENT_TRIES), samples):
            drawn += 1
            hit = bodies_penetrated(setting.world, obj, pose)
            for name, rel in riders:
                hit += [n for n in bodies_penetrated(setting.world, name, pose.compose(rel))
                        if n not in moving]
            if not hit:
                placement = pose
                break
            for name in hit:
                occupied[name] = occupied.get(name, 0) + 1
        if placement is None:
            movables = {name for name, _ in state.objects}
            bodies = sorted((n for n in occupied if n in movables), key=lambda n: -occupied[n])
            yield _obstruction(role["traj"], bodies, f"no free placement for {role['pose']}")
            if drawn == 0:
                return
            continue
        found = _try_place(setting, state, action, role, placement, rng, ctx)
        if isinstance(found, Failure):
            yield found
            continue
        yield _concretization(action, expected, found)


# -- the library ----------------------------------------------------------------------------------


def make_refiners(world: World, params: Mapping[str, Any], *,
                  grasps: GraspSampler | None = None,
                  placements: PlacementSampler | None = None,
                  return_home: bool = False, snap: Snap | None = None,
                  rests_on: Support | None = None) -> dict[str, ActionRefiner]:
    """The pick and place refiners for ``world``, with :class:`PickPlaceParams` ``params``.

    A domain may pass its own ``grasps`` (default: by the object's shape) and ``placements``
    (default: anywhere in the pose symbol's region); ``return_home``, ``snap`` (given the
    toolkit's ``place`` action and the placement sample) and ``rests_on`` (given the action)
    are the place options of the module docstring. Outcome names they know: pick ``ok`` and
    ``crushed`` (the object held, and flagged crushed), place ``ok``."""
    pp = PickPlaceParams.from_plain(params)
    opening = gripper_opening(world)

    def shape_grasps(action, pose, shape, robot_xy, rng):
        return default_grasps(action, pose, shape, robot_xy, rng, opening)

    setting = _Setting(Arm.of(world), pp, grasps or shape_grasps,
                       placements or default_placements(pp), return_home, snap, rests_on)

    def pick(state, action, outcomes, ctx):
        return _generate_pick(setting, state, action, ctx, outcomes)

    def place(state, action, outcomes, ctx):
        return _generate_place(setting, state, action, ctx, outcomes)

    return {"pick": ActionRefiner("pick", pick), "place": ActionRefiner("place", place)}


# -- for domains whose actions are the toolkit's under other names ------------------------------


def toolkit_action(schema: str, obj: str, pose: str = "") -> ActionRef:
    """The toolkit's ground ``pick`` of ``obj``, or ``place`` of it at pose symbol ``pose``
    (what :data:`common.pick_place.PICK` and ``PLACE`` bind), for a domain that refines its own
    actions (``(pick plank01 a)``, ``(set glass1)``) through these refiners."""
    if schema == "pick":
        return ActionRef("pick", (obj, f"grasp_{obj}", f"traj_pick_{obj}"))
    return ActionRef("place", (obj, pose or f"pose_{obj}", f"traj_place_{obj}"))


def toolkit_candidates(refiner: ActionRefiner, inner: ActionRef, state: ConcreteState,
                       ctx: RefineContext) -> Iterator[ActionConcretization | Failure]:
    """``refiner``'s candidates for ``inner`` with its one outcome ``ok``; failures without
    their facts (for a domain whose abstract model has no open predicates to learn them)."""
    for candidate in refiner.generate(state, inner, (GroundOutcome("ok", 1.0),), ctx):
        yield Failure((), candidate.reason) if isinstance(candidate, Failure) else candidate
