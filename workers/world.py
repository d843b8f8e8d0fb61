"""Build a PyBullet world from a :class:`~common.scene.Scene` and put concrete states into it.

One PyBullet client per process, always passed explicitly (``client``): nothing here keeps a
module-level connection. Worlds are for geometry only: they are never stepped, so bodies have no
meaningful mass, and never drawn, so they have no visual shapes (loading a URDF's visual meshes
was nine tenths of the Panda's load time, about 0.25 s of every world built; pictures come from
:mod:`workers.replay`'s own loader); ``movable`` decides whether a body is a static collision object (fixed bodies) or
a dynamic one (movable objects, mobile or flying robots), because Bullet never reports contacts
between two static objects.

Collision filtering (used by :mod:`workers.collision`):

- every robot link, and a mobile robot's platform, is in group :data:`ROBOT_GROUP` and collides
  with everything; obstacles (fixed bodies and free movable objects) are in
  :data:`OBSTACLE_GROUP` and do not collide with each other (their contacts are never needed and
  would cost time in every ``performCollisionDetection``); the held object, and the objects
  resting on it that ride along (a glass on a held tray: ``ConcreteState.carried``), are in
  :data:`HELD_GROUP` and collide with the robot and the obstacles, not with each other;
- self-collision is the URDF's (``URDF_USE_SELF_COLLISION``; PyBullet skips parent/child pairs)
  plus the spec's ``disabled_collisions`` turned off one by one with ``setCollisionFilterPair``;
- the held object's pairs with the spec's ``gripper_links`` are turned off while it is held.

A fixed robot's root link is a static object: it is checked against moving things (the held
object) but not against fixed bodies, which never move relative to it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import pybullet as p
import pybullet_data

from common.concrete_state import ConcreteState, HeldObject, Pose
from common.scene import Body, Box, Cylinder, RobotSpec, Scene, Shape, Sphere, Urdf

log = logging.getLogger(__name__)

ROBOT_GROUP = 1
HELD_GROUP = 2
OBSTACLE_GROUP = 4
_ROBOT_MASK = ROBOT_GROUP | HELD_GROUP | OBSTACLE_GROUP
_HELD_MASK = ROBOT_GROUP | OBSTACLE_GROUP
_OBSTACLE_MASK = ROBOT_GROUP | HELD_GROUP

CONTACT_BREAKING_THRESHOLD = 0.001
"""Bullet's contact breaking threshold (m), down from its 0.02 default: fewer positive-distance
contacts to decode per check (~20% faster). Not 0: at 0 Bullet's convex-convex narrowphase misses
penetrations of several centimetres (measured: 201 of 1,500 random Panda configurations disagreed
with ``getClosestPoints``; none at 0.001)."""

BASE_LINK = -1
"""PyBullet's index of a body's root link."""

_threshold = [0.02]
"""The contact breaking threshold in force in this process: Bullet keeps it in one global
(``gContactBreakingThreshold``), whatever client sets it. Bullet's default until a world is
built."""


def set_contact_breaking_threshold(value: float, client: int) -> float:
    """Set Bullet's process-wide contact breaking threshold (through ``client``); the value it
    replaces. Physics that needs another one than the worlds here (``workers.stability``) sets
    its own and puts the old one back."""
    previous = _threshold[0]
    p.setPhysicsEngineParameter(contactBreakingThreshold=value, physicsClientId=client)
    _threshold[0] = value
    return previous


@dataclass(frozen=True, eq=False)
class RobotModel:
    """The loaded robot: PyBullet ids and indices resolved from the spec's names.

    ``limits`` bounds the whole configuration vector (base coordinates, then joints).
    """

    spec: RobotSpec
    body: int
    joint_indices: tuple[int, ...]
    link_index: Mapping[str, int]
    ee_link: int | None
    gripper_links: tuple[int, ...]
    platform: int | None
    limits: tuple[tuple[float, float], ...]

    @property
    def dimension(self) -> int:
        """Length of the configuration vector."""
        return len(self.limits)


@dataclass(frozen=True, eq=False)
class World:
    """A scene loaded into one PyBullet client: body ids by name and the robot model."""

    client: int
    scene: Scene
    robot: RobotModel
    bodies: Mapping[str, int] = field(default_factory=dict)
    #: Each movable body's role in the collision filters as :func:`attach` last set them
    #: (``"held"``, ``"riding"`` or ``"obstacle"``), so that it changes only what differs.
    attached: dict[str, str] = field(default_factory=dict, repr=False)

    @property
    def names(self) -> Mapping[int, str]:
        """Body id -> name, the robot's (and its platform's) id mapping to ``"robot"``."""
        names = {bid: name for name, bid in self.bodies.items()}
        names[self.robot.body] = "robot"
        if self.robot.platform is not None:
            names[self.robot.platform] = "robot"
        return names


_spare_client: int | None = None
"""A client :func:`connect_spare` opened ahead of need (opening one takes about 12 ms)."""


def connect() -> int:
    """Open a PyBullet client (DIRECT, no GUI) of this process, or hand over the spare one, and
    return its id."""
    global _spare_client
    client, _spare_client = _spare_client, None
    if client is not None and p.isConnected(client):
        return client
    client = p.connect(p.DIRECT)
    p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
    return client


def connect_spare() -> None:
    """Open a client for the next :func:`connect` now, while there is nothing else to do (a
    worker joining, before its first job), unless one is open."""
    global _spare_client
    if _spare_client is None:
        _spare_client = connect()


def build_world(scene: Scene, client: int) -> World:
    """Load ``scene`` into the (empty) PyBullet client ``client`` and set its collision filters.

    Movable bodies start at their scene poses and the robot at its home configuration; use
    :func:`set_state` to load a concrete state.
    """
    p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
    # Few positive-distance contact points (they cost Python tuples in every getContactPoints);
    # see CONTACT_BREAKING_THRESHOLD for why not zero.
    set_contact_breaking_threshold(CONTACT_BREAKING_THRESHOLD, client)
    bodies: dict[str, int] = {}
    for body in scene.bodies:
        bid = _load_body(body, client)
        bodies[body.name] = bid
        group, mask = OBSTACLE_GROUP, _OBSTACLE_MASK
        for link in range(BASE_LINK, p.getNumJoints(bid, physicsClientId=client)):
            p.setCollisionFilterGroupMask(bid, link, group, mask, physicsClientId=client)
    robot = _load_robot(scene.robot, client)
    world = World(client, scene, robot, bodies)
    set_config(world, _home_vector(scene.robot))
    return world


# -- loading ------------------------------------------------------------------------------------


def _collision_shape(shape: Shape, client: int) -> int:
    if isinstance(shape, Box):
        kw = {"shapeType": p.GEOM_BOX, "halfExtents": list(shape.half_extents)}
    elif isinstance(shape, Cylinder):
        kw = {"shapeType": p.GEOM_CYLINDER, "radius": shape.radius, "height": shape.height}
    elif isinstance(shape, Sphere):
        kw = {"shapeType": p.GEOM_SPHERE, "radius": shape.radius}
    else:
        raise TypeError(f"not a primitive shape: {shape!r}")
    return p.createCollisionShape(physicsClientId=client, **kw)


def _create_primitive(shape: Shape, pose: Pose, dynamic: bool, client: int) -> int:
    return p.createMultiBody(
        baseMass=1.0 if dynamic else 0.0,
        baseCollisionShapeIndex=_collision_shape(shape, client),
        baseVisualShapeIndex=-1,
        basePosition=list(pose.position),
        baseOrientation=list(pose.orientation),
        physicsClientId=client,
    )


def _load_body(body: Body, client: int) -> int:
    if isinstance(body.shape, Urdf):
        # A movable URDF keeps its own (dynamic) base; a fixed one is bolted (static).
        return p.loadURDF(
            body.shape.path,
            list(body.pose.position),
            list(body.pose.orientation),
            useFixedBase=not body.movable,
            globalScaling=body.shape.scale,
            flags=p.URDF_IGNORE_VISUAL_SHAPES,
            physicsClientId=client,
        )
    return _create_primitive(body.shape, body.pose, body.movable, client)


def _load_robot(spec: RobotSpec, client: int) -> RobotModel:
    if spec.urdf is not None:
        flags = p.URDF_IGNORE_VISUAL_SHAPES
        if spec.self_collision:
            flags |= p.URDF_USE_SELF_COLLISION
        body = p.loadURDF(
            spec.urdf.path,
            list(spec.base_pose.position),
            list(spec.base_pose.orientation),
            useFixedBase=spec.kind == "fixed",  # a moving base must be dynamic to be checked
            globalScaling=spec.urdf.scale,
            flags=flags,
            physicsClientId=client,
        )
    else:
        assert spec.shape is not None
        body = _create_primitive(spec.shape, spec.base_pose, True, client)

    link_index: dict[str, int] = {"base": BASE_LINK}
    joint_index: dict[str, int] = {}
    joint_limits: dict[str, tuple[float, float]] = {}
    base_name = p.getBodyInfo(body, physicsClientId=client)[0].decode()
    link_index[base_name] = BASE_LINK
    for j in range(p.getNumJoints(body, physicsClientId=client)):
        info = p.getJointInfo(body, j, physicsClientId=client)
        joint_index[info[1].decode()] = j
        link_index[info[12].decode()] = j
        joint_limits[info[1].decode()] = (float(info[8]), float(info[9]))
    missing = [n for n in spec.active_joints if n not in joint_index]
    if missing:
        raise ValueError(f"robot {spec.name!r} has no joints {missing}")
    joints = tuple(joint_index[n] for n in spec.active_joints)
    limits = spec.joint_limits or tuple(joint_limits[n] for n in spec.active_joints)
    for name, value in spec.fixed_joint_values:
        p.resetJointState(body, joint_index[name], value, physicsClientId=client)

    links = range(BASE_LINK, p.getNumJoints(body, physicsClientId=client))
    for link in links:
        p.setCollisionFilterGroupMask(body, link, ROBOT_GROUP, _ROBOT_MASK, physicsClientId=client)
    for a, b in spec.disabled_collisions:
        p.setCollisionFilterPair(
            body, body, link_index[a], link_index[b], 0, physicsClientId=client
        )

    platform = None
    if spec.platform is not None:
        platform = _create_primitive(spec.platform, spec.base_pose, True, client)
        p.setCollisionFilterGroupMask(
            platform, BASE_LINK, ROBOT_GROUP, _ROBOT_MASK, physicsClientId=client
        )
        # The arm is bolted on the platform: its root link always touches it.
        p.setCollisionFilterPair(platform, body, BASE_LINK, BASE_LINK, 0, physicsClientId=client)

    ee = None if spec.ee_link is None else link_index[spec.ee_link]
    gripper = tuple(link_index[n] for n in spec.gripper_links)
    return RobotModel(
        spec=spec,
        body=body,
        joint_indices=joints,
        link_index=link_index,
        ee_link=ee,
        gripper_links=gripper,
        platform=platform,
        limits=tuple(spec.base_limits) + tuple(limits),
    )


def _home_vector(spec: RobotSpec) -> tuple[float, ...]:
    return spec.vector_from_config(spec.home_config()) if spec.home or spec.base_dims else ()


# -- setting states -----------------------------------------------------------------------------


def make_config_setter(world: World):
    """A fast ``set(q)`` for this world's robot: the hot path of every collision check.

    Resets the base (mobile/flying robots; the platform follows) with
    ``resetBasePositionAndOrientation`` and all active joints with one
    ``resetJointStatesMultiDof``. The base coordinates give the root link's own (URDF) frame;
    ``resetBasePositionAndOrientation`` sets its *inertial* frame (``panda_link0``'s is 5 cm
    above its URDF frame), so the pose given to it is the base pose composed with the root
    link's local inertial frame (``getDynamicsInfo(body, -1)``).
    """
    robot = world.robot
    cid = world.client
    body = robot.body
    joints = list(robot.joint_indices)
    kind = robot.spec.kind
    n_base = robot.spec.base_dims
    reset_joints = p.resetJointStatesMultiDof
    reset_base = p.resetBasePositionAndOrientation
    z0 = robot.spec.base_pose.position[2]
    platform = robot.platform
    off = robot.spec.platform_offset.position
    inertial_pos, inertial_orn = p.getDynamicsInfo(body, BASE_LINK, physicsClientId=cid)[3:5]
    ix, iy, iz = inertial_pos
    upright = max(abs(v - w) for v, w in zip(inertial_orn, (0.0, 0.0, 0.0, 1.0))) < 1e-12
    multiply = p.multiplyTransforms
    sin, cos = math.sin, math.cos

    def set_joints(q: Sequence[float]) -> None:
        reset_joints(body, joints, [[v] for v in q[n_base:]], physicsClientId=cid)

    if kind == "fixed":

        def set_arm(q: Sequence[float]) -> None:  # no base: no slicing
            reset_joints(body, joints, [[v] for v in q], physicsClientId=cid)

        return set_arm

    def set_base_and_joints(q: Sequence[float]) -> None:
        if kind == "mobile":
            x, y, yaw = q[0], q[1], q[2]
            z = z0
        else:
            x, y, z, yaw = q[0], q[1], q[2], q[3]
        quat = (0.0, 0.0, sin(yaw / 2.0), cos(yaw / 2.0))
        c, s = cos(yaw), sin(yaw)
        if upright:  # the root link's frame, turned by yaw, times its inertial offset
            inertial = (x + c * ix - s * iy, y + s * ix + c * iy, z + iz), quat
        else:
            inertial = multiply((x, y, z), quat, inertial_pos, inertial_orn)
        reset_base(body, *inertial, physicsClientId=cid)
        if platform is not None:
            pos = (x + c * off[0] - s * off[1], y + s * off[0] + c * off[1], z + off[2])
            reset_base(platform, pos, quat, physicsClientId=cid)
        if joints:
            set_joints(q)

    return set_base_and_joints


def set_config(world: World, q: Sequence[float]) -> None:
    """Put the robot at configuration vector ``q`` (see :mod:`common.scene`)."""
    make_config_setter(world)(q)


def ee_pose(world: World) -> Pose:
    """World pose of the robot's end-effector link frame at the current configuration."""
    robot = world.robot
    if robot.ee_link is None:
        pos, orn = p.getBasePositionAndOrientation(robot.body, physicsClientId=world.client)
    else:
        state = p.getLinkState(
            robot.body, robot.ee_link, computeForwardKinematics=True, physicsClientId=world.client
        )
        pos, orn = state[4], state[5]
    return Pose(pos, orn)


def attach(world: World, held: HeldObject | None,
           carried: Sequence[tuple[str, Pose]] = ()) -> None:
    """Make ``held`` the object in the gripper (``None``: the gripper is empty), with the
    ``carried`` objects (each with its pose in the held object's frame) riding on it.

    Sets collision groups and gripper pairs for every movable body whose role changed since the
    last call (so any previous attachment is undone) and moves the held and carried objects to
    the gripper at the current configuration.
    """
    robot = world.robot
    cid = world.client
    riding = {name for name, _ in carried}
    if riding and held is None:
        raise ValueError("objects can only ride on a held object")
    for name in world.scene.movable_names:
        is_held = held is not None and held.name == name
        moves = is_held or name in riding
        role = "held" if is_held else "riding" if moves else "obstacle"
        if world.attached.get(name) == role:
            continue
        bid = world.bodies[name]
        group, mask = (HELD_GROUP, _HELD_MASK) if moves else (OBSTACLE_GROUP, _OBSTACLE_MASK)
        for link in range(BASE_LINK, p.getNumJoints(bid, physicsClientId=cid)):
            p.setCollisionFilterGroupMask(bid, link, group, mask, physicsClientId=cid)
        for link in robot.gripper_links:
            p.setCollisionFilterPair(
                robot.body, bid, link, BASE_LINK, 0 if is_held else 1, physicsClientId=cid
            )
        world.attached[name] = role
    if held is not None:
        for name in (held.name, *riding):
            if name not in world.scene.movable_names:
                raise ValueError(f"{name!r} is not a movable body")
        place_held(world, held, carried)


def place_held(world: World, held: HeldObject,
               carried: Sequence[tuple[str, Pose]] = ()) -> Pose:
    """Move the held object to ``ee_pose * grasp`` (and each carried one to that pose times its
    own) and return the held object's world pose."""
    ee = ee_pose(world)
    pos, orn = p.multiplyTransforms(
        ee.position, ee.orientation, held.grasp.position, held.grasp.orientation
    )
    p.resetBasePositionAndOrientation(
        world.bodies[held.name], pos, orn, physicsClientId=world.client
    )
    for name, rel in carried:
        cpos, corn = p.multiplyTransforms(pos, orn, rel.position, rel.orientation)
        p.resetBasePositionAndOrientation(world.bodies[name], cpos, corn,
                                          physicsClientId=world.client)
    return Pose(pos, orn)


def set_state(world: World, state: ConcreteState) -> None:
    """Load a concrete state: robot configuration, free object poses, held and carried objects.

    Every movable body ends up where ``state`` says, whatever the world held before (worlds are
    reused across jobs): at its pose in ``state.objects``, in the gripper if it is the held
    object, riding on it if it is carried, else back at its scene pose. Flags are the domain's business (e.g. a refiner may hide
    a crushed can); they are ignored here.
    """
    spec = world.robot.spec
    set_config(world, spec.vector_from_config(state.robot))
    poses = dict(state.objects)
    unknown = set(poses) - set(world.scene.movable_names)
    if unknown:
        raise ValueError(f"not movable bodies of this scene: {sorted(unknown)}")
    for body in world.scene.bodies:
        if body.movable and (state.held is None or body.name != state.held.name):
            pose = poses.get(body.name, body.pose)
            p.resetBasePositionAndOrientation(
                world.bodies[body.name],
                pose.position,
                pose.orientation,
                physicsClientId=world.client,
            )
    attach(world, state.held, state.carried())


def object_pose(world: World, name: str) -> Pose:
    """Current world pose of body ``name``."""
    pos, orn = p.getBasePositionAndOrientation(world.bodies[name], physicsClientId=world.client)
    return Pose(pos, orn)


def grasp_from_poses(ee: Pose, obj: Pose) -> Pose:
    """The grasp (object pose in the end-effector frame) for given world poses of both."""
    inv_pos, inv_orn = p.invertTransform(ee.position, ee.orientation)
    pos, orn = p.multiplyTransforms(inv_pos, inv_orn, obj.position, obj.orientation)
    return Pose(pos, orn)
