"""Small hand-built policy files for validator tests: valid as built, so that a test can add
exactly one defect and know it is the only one.

Every policy is on the pick-and-place scene (a fixed Panda at a table, cans ``can1``..``can3``,
a bin) and returned as its JSON data (``policy_to_plain``), the form a test tampers with. The
arm only turns about its first joint from the home configuration, where the gripper points
straight down: the carried can hangs upright below the fingers and high above the table.

Geometry is computed with the refiners' world (:mod:`workers.world`), not with the validator's
replay code (:mod:`workers.replay`) that the tests check.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import pybullet as p

from common.concrete_state import ConcreteState, HeldObject, Pose, RobotConfig
from common.pick_place import CAN_HEIGHT, pick_place_scene
from common.policy_file import PolicyEdge, PolicyFile, PolicyNode, PolicyOutcome, policy_to_plain
from common.problem import Goal, GoalCondition
from common.refinement import ActionRef, Effect, Segment
from common.scene import PANDA_HOME, Body, Box, Scene

HOME = PANDA_HOME
GRASP = Pose((0.0, 0.0, 0.035))
"""The can's centre 3.5 cm beyond the grasp target along the gripper's axis, upright when the
gripper points down: the can spans 2.5 cm above to 9.5 cm below the grasp target (12 cm tall)."""
CAN_BELOW_GRASP_TARGET = GRASP.position[2] + CAN_HEIGHT / 2
"""How far the held can's bottom is below the grasp target (9.5 cm)."""
PANDA_JOINT1_UPPER = 2.9671
"""``panda_joint1``'s upper limit in pybullet_data's ``franka_panda/panda.urdf`` (read from the
URDF; the scene's ``joint_limits`` is ``null``, so this is the limit the file records)."""


def turned(j1: float) -> tuple[float, ...]:
    """The home configuration with the first joint (the vertical axis at the base) at ``j1``."""
    return (j1,) + HOME[1:]


def scene(obstacles: Sequence[Body] = ()) -> Scene:
    return pick_place_scene(obstacles=tuple(obstacles)).scene


@lru_cache(maxsize=None)
def ee_at(q: tuple[float, ...]) -> Pose:
    """World pose of the Panda's grasp target at configuration ``q`` (the refiners' world)."""
    from workers.world import build_world, connect, ee_pose, set_config

    client = connect()
    try:
        world = build_world(scene(), client)
        set_config(world, q)
        return ee_pose(world)
    finally:
        p.disconnect(client)


def held_at(q: tuple[float, ...], grasp: Pose = GRASP) -> Pose:
    """Where a held object with ``grasp`` is at configuration ``q``: ``ee * grasp``."""
    ee = ee_at(q)
    pos, orn = p.multiplyTransforms(ee.position, ee.orientation, grasp.position,
                                    grasp.orientation)
    return Pose(tuple(pos), tuple(orn))


def _objects(sc: Scene, **poses: Pose | None) -> dict[str, Pose]:
    """Movable bodies at their scene poses, overridden by ``poses`` (``None``: left out, held)."""
    objects = {b.name: b.pose for b in sc.bodies if b.movable}
    for name, pose in poses.items():
        if pose is None:
            objects.pop(name)
        else:
            objects[name] = pose
    return objects


def _state(q, objects, held=None, flags=None) -> ConcreteState:
    return ConcreteState.make(RobotConfig(tuple(q)), objects, held, flags)


def pick_policy(outcomes: Sequence[tuple[str, float]] = (("ok", 0.8), ("crushed", 0.2)),
                held_name: str = "can1") -> dict:
    """n0 --pick can1--> one child per outcome (n1, n2, ...).

    can1 waits in mid-air where the gripper at home has it with :data:`GRASP`; the trajectory
    grasps it there (segment 0: the hand empty at home; segment 1: holding ``held_name``) and
    turns the first joint to 0.4 rad. Each child holds can1 at the trajectory's end; every
    outcome but the first also sets the flag ``crushed:can1``. n1 is a goal leaf (goal: hold
    can1), the others are open leaves.
    """
    sc = scene()
    start, end = HOME, turned(0.4)
    root = _state(start, _objects(sc, can1=held_at(start)))
    grasp = HeldObject(held_name, GRASP)
    children = []
    for k, (name, _) in enumerate(outcomes):
        flags = None if k == 0 else {"crushed:can1": True}
        state = _state(end, _objects(sc, can1=None), HeldObject("can1", GRASP), flags)
        children.append(PolicyNode(k + 1, state, ("(holding can1)",),
                                   "goal" if k == 0 else "open"))
    edge = PolicyEdge(
        ActionRef("pick", ("can1", "grasp_can1", "traj_pick_can1")), True,
        (("grasp_can1", GRASP.to_list()),),
        (Segment((start,), None), Segment((start, end), grasp)),
        tuple(PolicyOutcome(name, prob, Effect(("(holding can1)",), ("(handempty)",)), k + 1)
              for k, (name, prob) in enumerate(outcomes)),
    )
    nodes = (PolicyNode(0, root, ("(handempty)",), None, edge), *children)
    goal = Goal(("(holding can1)",), (GoalCondition("held", object="can1"),))
    return policy_to_plain(PolicyFile(sc, goal, 0, nodes))


OBSTACLE_HALF = (0.02, 0.02, 0.08)
OBSTACLE_TOP_BELOW_GRASP_TARGET = 0.04
"""The obstacle's top is 4 cm below the gripper's grasp target at home: the fingertips pass
over it, the held can (down to 9.5 cm below the grasp target) runs 5.5 cm deep into it."""


def obstacle_under_home() -> Body:
    """A fixed 4 x 4 x 16 cm post right under the gripper at home (see
    :data:`OBSTACLE_TOP_BELOW_GRASP_TARGET`)."""
    x, y, z = ee_at(HOME).position
    centre = z - OBSTACLE_TOP_BELOW_GRASP_TARGET - OBSTACLE_HALF[2]
    return Body("obstacle", Box(OBSTACLE_HALF), Pose((x, y, centre)))


def can2_under_home() -> Pose:
    """can2 (upright, 12 cm) standing in mid-air under the gripper at home, its top 3 cm above
    the bottom of a can held with :data:`GRASP` (6.5 cm below the grasp target)."""
    x, y, z = ee_at(HOME).position
    top = z - CAN_BELOW_GRASP_TARGET + 0.03
    return Pose((x, y, top - CAN_HEIGHT / 2))


def carry_policy(*, obstacle: str | None = None, holding: bool = True,
                 segment_holds: str = "can1") -> dict:
    """n0 --move--> n1 (goal leaf): one straight motion of the first joint from -0.4 to 0.4 rad,
    through the home configuration.

    ``holding``: the robot holds can1 with :data:`GRASP` all along (else can1 stays on the
    table and the hand is empty); ``segment_holds`` names what the trajectory's segment says it
    holds (when ``holding``). ``obstacle``: ``None``, ``"box"`` (the fixed
    :func:`obstacle_under_home` added to the scene) or ``"can2"`` (can2 at
    :func:`can2_under_home`) — in the way of the held can at home, not of the arm.
    """
    sc = scene([obstacle_under_home()] if obstacle == "box" else [])
    start, end = turned(-0.4), turned(0.4)
    poses: dict[str, Pose | None] = {"can1": None} if holding else {}
    if obstacle == "can2":
        poses["can2"] = can2_under_home()
    objects = _objects(sc, **poses)
    held = HeldObject("can1", GRASP) if holding else None
    along = HeldObject(segment_holds, GRASP) if holding else None
    edge = PolicyEdge(ActionRef("move", ("home_left", "home_right")), True, (),
                      (Segment((start, end), along),),
                      (PolicyOutcome("ok", 1.0, Effect(), 1),))
    nodes = (PolicyNode(0, _state(start, objects, held), None, None, edge),
             PolicyNode(1, _state(end, objects, held), None, "goal"))
    return policy_to_plain(PolicyFile(sc, Goal(), 0, nodes))


def turn_policy(path: Sequence[tuple[float, ...]],
                joint_limits: Sequence[tuple[float, float]] | None = None) -> dict:
    """n0 --move--> n1 (goal leaf), the hand empty: one segment through ``path`` (from home),
    with ``joint_limits`` recorded in the file's robot (``None``: the URDF's)."""
    data_scene = scene()
    objects = _objects(data_scene)
    edge = PolicyEdge(ActionRef("move", ("home", "away")), True, (),
                      (Segment(tuple(path), None),), (PolicyOutcome("ok", 1.0, Effect(), 1),))
    nodes = (PolicyNode(0, _state(path[0], objects), None, None, edge),
             PolicyNode(1, _state(path[-1], objects), None, "goal"))
    data = policy_to_plain(PolicyFile(data_scene, Goal(), 0, nodes))
    data["scene"]["robot"]["joint_limits"] = (
        None if joint_limits is None else [list(lim) for lim in joint_limits])
    return data


def node(data: dict, node_id: int) -> dict:
    """The node with id ``node_id`` in policy data."""
    return next(n for n in data["nodes"] if n["id"] == node_id)
