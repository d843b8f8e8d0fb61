"""A replay world for policy files, built by code of its own: the validator's and renderer's
simulator.

``stamp validate`` must check a policy with nothing but PyBullet and the file, so this module
does not reuse the refiners' world (``workers.world``) or collision checker
(``workers.collision``): it loads the file's scene itself and finds collisions with pairwise
``getClosestPoints`` queries (exact distances between two bodies' shapes, independent of
collision filters and contact manifolds), where the refiners use one
``performCollisionDetection`` and filtered contact points. A bug in one is then unlikely to hide
in the other.

What is checked at a configuration (:meth:`ReplayWorld.penetrations`), each pair with a
penetration deeper than the margin (1 mm, the refiners' :data:`PENETRATION_MARGIN` too):

- the robot's links (and a mobile robot's platform) against every scene body that is not held,
  except a fixed robot's root link against fixed bodies (neither ever moves: how the robot is
  mounted is the scene's business, not the policy's; the refiners' world skips that pair too);
- robot link pairs against each other, except parent/child pairs and the file's
  ``disabled_collisions`` (what ``URDF_USE_SELF_COLLISION`` plus the spec disables);
- the held object against every other scene body, a mobile robot's platform and every robot
  link except the ``gripper_links``; the platform against the arm's root link is not checked
  (bolted together).

A pair is queried only when the axis-aligned bounding boxes Bullet keeps for its two sides
overlap (``getAABB``): boxes that do not overlap hold shapes that cannot touch, so this skips
queries (most pairs are far apart), never collisions.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import pybullet as p
import pybullet_data

from common.concrete_state import ConcreteState, HeldObject, Pose
from common.scene import Box, Cylinder, Scene, Shape, Sphere, Urdf

PENETRATION_MARGIN = 1e-3
"""Metres of penetration tolerated (touching); deeper is a collision."""


@dataclass(frozen=True)
class Penetration:
    """Two things overlapping: ``a`` and ``b`` are ``"body"`` or ``"robot/link"``; ``depth`` m."""

    a: str
    b: str
    depth: float

    def describe(self) -> str:
        return f"{self.a} penetrates {self.b} by {self.depth * 1000:.1f} mm"


@dataclass(frozen=True, eq=False)
class ReplayWorld:
    """A file's scene loaded in one PyBullet client, with what replaying needs resolved."""

    client: int
    scene: Scene
    robot: int
    platform: int | None
    joints: tuple[int, ...]
    bodies: dict[str, int]
    link_names: dict[int, str]
    ee_link: int | None
    gripper_links: frozenset[int]
    self_pairs: tuple[tuple[int, int], ...]
    joint_limits: tuple[tuple[float, float], ...]
    margin: float = PENETRATION_MARGIN
    _names: dict[int, str] = field(default_factory=dict)
    robot_links: tuple[int, ...] = ()
    """The robot's links that have collision geometry."""
    body_links: dict[int, tuple[int, ...]] = field(default_factory=dict)
    """Every scene body's links, by body id (``-1``: the base)."""
    _boxes: list[Box3] = field(default_factory=list)
    """Each scene body's box (in ``bodies`` order), kept current by :meth:`place`: scene bodies
    move only there."""
    _box_row: dict[int, int] = field(default_factory=dict)
    _pair_rows: tuple[tuple[int, int], ...] = ()
    """Positions in ``robot_links`` of each ``self_pairs`` entry's two links."""

    # -- posing --------------------------------------------------------------------------------
    def set_config(self, q: Sequence[float]) -> None:
        """Put the robot at configuration vector ``q`` (base coordinates first).

        The base coordinates give the root link's URDF frame; PyBullet's base pose is the root
        link's *inertial* frame (``panda_link0``'s is 5 cm above its URDF frame), so the robot
        is reset to the base pose times the root link's local inertial frame."""
        spec = self.scene.robot
        cid = self.client
        base = spec.base_from_vector(q)
        if base is not None:
            position, orientation = base
            inertial = p.getDynamicsInfo(self.robot, -1, physicsClientId=cid)[3:5]
            p.resetBasePositionAndOrientation(
                self.robot, *p.multiplyTransforms(position, orientation, *inertial),
                physicsClientId=cid)
            if self.platform is not None:
                offset = spec.platform_offset
                pos, orn = p.multiplyTransforms(position, orientation,
                                                offset.position, offset.orientation)
                p.resetBasePositionAndOrientation(self.platform, pos, orn, physicsClientId=cid)
        if self.joints:
            p.resetJointStatesMultiDof(self.robot, self.joints,
                                       [[v] for v in q[spec.base_dims:]], physicsClientId=cid)

    def _ee_transform(self) -> tuple[Sequence[float], Sequence[float]]:
        if self.ee_link is None:
            return p.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
        s = p.getLinkState(self.robot, self.ee_link, computeForwardKinematics=True,
                           physicsClientId=self.client)
        return s[4], s[5]

    def ee_pose(self) -> Pose:
        """World pose of the end-effector link at the current configuration."""
        return Pose(*self._ee_transform())

    def held_pose(self, held: HeldObject) -> Pose:
        """Where the held object is at the current configuration: ``ee * grasp``."""
        return Pose(*self._held_transform(held))

    def _held_transform(self, held: HeldObject) -> tuple[Sequence[float], Sequence[float]]:
        pos, orn = self._ee_transform()
        return p.multiplyTransforms(pos, orn, held.grasp.position, held.grasp.orientation)

    def place(self, name: str, pose: Pose) -> None:
        """Move body ``name`` to ``pose``."""
        self._move(self.bodies[name], pose.position, pose.orientation)

    def carry(self, held: HeldObject, carried: Sequence[tuple[str, Pose]] = ()) -> None:
        """Move the held object to where the gripper has it (:meth:`held_pose`), and each
        carried one (with its pose in the held object's frame) along with it."""
        pos, orn = self._held_transform(held)
        self._move(self.bodies[held.name], pos, orn)
        for name, rel in carried:
            self._move(self.bodies[name],
                       *p.multiplyTransforms(pos, orn, rel.position, rel.orientation))

    def _move(self, body: int, position: Sequence[float], orientation: Sequence[float]) -> None:
        p.resetBasePositionAndOrientation(body, position, orientation,
                                          physicsClientId=self.client)
        self._refresh_box(body)

    def load_state(self, state: ConcreteState) -> None:
        """Robot at the state's configuration, free objects at their poses (movable bodies the
        state does not mention at their scene poses), the held object in the gripper and what
        rests on it riding along."""
        self.set_config(self.scene.robot.vector_from_config(state.robot))
        poses = dict(state.objects)
        for body in self.scene.bodies:
            if body.movable and (state.held is None or body.name != state.held.name):
                self.place(body.name, poses.get(body.name, body.pose))
        if state.held is not None:
            self.carry(state.held, state.carried())

    # -- checking ------------------------------------------------------------------------------
    def _label(self, body: int, link: int) -> str:
        if body == self.robot:
            return f"robot/{self.link_names.get(link, str(link))}"
        if body == self.platform:
            return "robot/platform"
        return self._names.get(body, str(body))

    @cached_property
    def _bolted(self) -> bool:
        return self.scene.robot.kind == "fixed"

    @cached_property
    def _fixed(self) -> frozenset[str]:
        return frozenset(b.name for b in self.scene.bodies if not b.movable)

    def _deepest(self, a: int, b: int, skip_root: bool = False, **kw
                 ) -> tuple[float, int, int] | None:
        worst = None
        for c in p.getClosestPoints(a, b, 0.0, physicsClientId=self.client, **kw):
            if skip_root and c[3] == -1:
                continue
            if c[8] < -self.margin and (worst is None or c[8] < worst[0]):
                worst = (c[8], c[3], c[4])
        return worst

    def _body_box(self, body: int) -> Box3:
        """The box around all of a body's links."""
        return _union([p.getAABB(body, link, physicsClientId=self.client)
                       for link in self.body_links.get(body, (-1,))])

    def _refresh_box(self, body: int) -> None:
        self._boxes[self._box_row[body]] = self._body_box(body)

    def penetrations(self, held: HeldObject | None, *, first_only: bool = False,
                     carried: Sequence[str] = ()) -> list[Penetration]:
        """Collisions at the current poses (see the module docstring); the ``carried`` objects
        ride on the held one and are checked like it, against every robot link, the platform
        and every body but the held one and each other."""
        found: list[Penetration] = []
        held_id = None if held is None else self.bodies[held.name]

        def add(a: int, b: int, hit) -> bool:
            depth, la, lb = hit
            found.append(Penetration(self._label(a, la), self._label(b, lb), -depth))
            return first_only

        cid = self.client
        links = [p.getAABB(self.robot, link, physicsClientId=cid) for link in self.robot_links]
        robot_box = _union(links)
        boxes = self._boxes
        movers = [(self.robot, [_meets(robot_box, box) and _meets_any(box, links)
                                for box in boxes])]
        if self.platform is not None:
            platform_box = self._body_box(self.platform)
            movers.append((self.platform, [_meets(platform_box, box) for box in boxes]))
        for mover, near in movers:
            for (name, bid), close in zip(self.bodies.items(), near):
                if bid == held_id or not close:
                    continue
                hit = self._deepest(mover, bid, skip_root=(
                    mover == self.robot and self._bolted and name in self._fixed))
                if hit and add(mover, bid, hit):
                    return found
        for k, (a, b) in enumerate(self._pair_rows):
            if _meets(links[a], links[b]):
                a, b = self.self_pairs[k]
                hit = self._deepest(self.robot, self.robot, linkIndexA=a, linkIndexB=b)
                if hit and add(self.robot, self.robot, hit):
                    return found
        if self.platform is not None and _meets_any(platform_box, links):
            for c in p.getClosestPoints(self.platform, self.robot, 0.0, physicsClientId=cid):
                if c[4] != -1 and c[8] < -self.margin:
                    if add(self.platform, self.robot, (c[8], c[3], c[4])):
                        return found
                    break
        if held_id is not None:
            held_box = boxes[self._box_row[held_id]]
            for bid, box in zip(self.bodies.values(), boxes):
                if bid == held_id or not _meets(held_box, box):
                    continue
                hit = self._deepest(held_id, bid)
                if hit and add(held_id, bid, hit):
                    return found
            worst = None
            points = (p.getClosestPoints(held_id, self.robot, 0.0, physicsClientId=cid)
                      if _meets_any(held_box, links) else ())
            for c in points:
                deeper = worst is None or c[8] < worst[0]
                if c[4] not in self.gripper_links and c[8] < -self.margin and deeper:
                    worst = (c[8], c[3], c[4])
            if worst and add(held_id, self.robot, worst):
                return found
            if self.platform is not None and _meets(held_box, platform_box):
                hit = self._deepest(held_id, self.platform)
                if hit and add(held_id, self.platform, hit):
                    return found
        riding = {self.bodies[name] for name in carried}
        for rid in riding:
            rbox = boxes[self._box_row[rid]]
            for bid, box in zip(self.bodies.values(), boxes):
                if bid == held_id or bid in riding or not _meets(rbox, box):
                    continue
                hit = self._deepest(rid, bid)
                if hit and add(rid, bid, hit):
                    return found
            if self.platform is not None and _meets(rbox, self._body_box(self.platform)):
                hit = self._deepest(rid, self.platform)
                if hit and add(rid, self.platform, hit):
                    return found
        return found

    def body_penetrations(self, name: str) -> list[Penetration]:
        """What body ``name`` penetrates at the current poses: every other scene body and the
        robot (an object an outcome reveals must touch nothing, see ``workers.validate``)."""
        found = []
        body = self.bodies[name]
        others = [b for b in self.bodies.values() if b != body] + [self.robot]
        if self.platform is not None:
            others.append(self.platform)
        for other in others:
            hit = self._deepest(body, other)
            if hit:
                found.append(Penetration(name, self._label(other, hit[2]), -hit[0]))
        return found

    def close(self) -> None:
        """Disconnect the client."""
        p.disconnect(self.client)


Box3 = tuple[Sequence[float], Sequence[float]]
"""An axis-aligned box: its low and high corners."""


def _union(boxes: Sequence[Box3]) -> Box3:
    """The box around ``boxes`` (none: a box that meets nothing)."""
    if not boxes:
        return (math.inf,) * 3, (-math.inf,) * 3
    if len(boxes) == 1:
        return boxes[0]
    lows, highs = zip(*boxes)
    return tuple(map(min, zip(*lows))), tuple(map(max, zip(*highs)))


def _meets(a: Box3, b: Box3) -> bool:
    """Whether two boxes overlap (touching counts)."""
    (al, ah), (bl, bh) = a, b
    return (al[0] <= bh[0] and bl[0] <= ah[0] and al[1] <= bh[1] and bl[1] <= ah[1]
            and al[2] <= bh[2] and bl[2] <= ah[2])


def _meets_any(box: Box3, others: Sequence[Box3]) -> bool:
    """Whether ``box`` overlaps any of ``others`` (:func:`_meets`, inlined: a hot loop)."""
    (l0, l1, l2), (h0, h1, h2) = box
    for low, high in others:
        if (low[0] <= h0 and l0 <= high[0] and low[1] <= h1 and l1 <= high[1]
                and low[2] <= h2 and l2 <= high[2]):
            return True
    return False


def _shape(shape: Shape, color: Sequence[float], client: int) -> tuple[int, int]:
    if isinstance(shape, Box):
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(shape.half_extents),
                                     physicsClientId=client)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=list(shape.half_extents),
                                  rgbaColor=list(color), physicsClientId=client)
    elif isinstance(shape, Cylinder):
        col = p.createCollisionShape(p.GEOM_CYLINDER, radius=shape.radius, height=shape.height,
                                     physicsClientId=client)
        vis = p.createVisualShape(p.GEOM_CYLINDER, radius=shape.radius, length=shape.height,
                                  rgbaColor=list(color), physicsClientId=client)
    elif isinstance(shape, Sphere):
        col = p.createCollisionShape(p.GEOM_SPHERE, radius=shape.radius, physicsClientId=client)
        vis = p.createVisualShape(p.GEOM_SPHERE, radius=shape.radius, rgbaColor=list(color),
                                  physicsClientId=client)
    else:
        raise TypeError(f"not a primitive shape: {shape!r}")
    return col, vis


def _body(shape: Shape, pose: Pose, color: Sequence[float], client: int) -> int:
    if isinstance(shape, Urdf):
        return p.loadURDF(shape.path, list(pose.position), list(pose.orientation),
                          useFixedBase=True, globalScaling=shape.scale, physicsClientId=client)
    col, vis = _shape(shape, color, client)
    return p.createMultiBody(0.0, col, vis, list(pose.position), list(pose.orientation),
                             physicsClientId=client)


class SceneLoadError(ValueError):
    """The file's scene cannot be built (a URDF that does not load, an unknown joint or link):
    ``field`` is the JSON path of the culprit in the policy file (``scene.bodies[2].shape``)."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}")


def load_replay_world(scene: Scene, client: int | None = None) -> ReplayWorld:
    """Load ``scene`` into ``client`` (a fresh DIRECT client when ``None``).

    Raises :class:`SceneLoadError` (after disconnecting a client it opened) when the scene does
    not load.
    """
    own = client is None
    if client is None:
        client = p.connect(p.DIRECT)
    try:
        return _load(scene, client)
    except BaseException:
        if own:
            p.disconnect(client)
        raise


def _load(scene: Scene, client: int) -> ReplayWorld:
    p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
    bodies = {}
    for i, b in enumerate(scene.bodies):
        try:
            bodies[b.name] = _body(b.shape, b.pose, b.color, client)
        except (p.error, TypeError) as exc:
            raise SceneLoadError(f"scene.bodies[{i}].shape", f"body {b.name!r}: {exc}") from None
    spec = scene.robot
    if spec.urdf is not None:
        try:
            robot = p.loadURDF(spec.urdf.path, list(spec.base_pose.position),
                               list(spec.base_pose.orientation), useFixedBase=True,
                               globalScaling=spec.urdf.scale, physicsClientId=client)
        except p.error as exc:
            raise SceneLoadError("scene.robot.urdf", f"{spec.urdf.path}: {exc}") from None
    else:
        assert spec.shape is not None
        robot = _body(spec.shape, spec.base_pose, spec.color, client)
    platform = None
    if spec.platform is not None:
        platform = _body(spec.platform, spec.base_pose, spec.color, client)
    joint_by_name, link_by_name, parent, urdf_limits = {}, {}, {}, {}
    link_by_name["base"] = -1
    link_by_name[p.getBodyInfo(robot, physicsClientId=client)[0].decode()] = -1
    for j in range(p.getNumJoints(robot, physicsClientId=client)):
        info = p.getJointInfo(robot, j, physicsClientId=client)
        joint_by_name[info[1].decode()] = j
        link_by_name[info[12].decode()] = j
        parent[j] = info[16]
        urdf_limits[info[1].decode()] = (float(info[8]), float(info[9]))
    for field_name, names in (
        ("active_joints", spec.active_joints),
        ("fixed_joint_values", [n for n, _ in spec.fixed_joint_values]),
    ):
        unknown = [n for n in names if n not in joint_by_name]
        if unknown:
            raise SceneLoadError(f"scene.robot.{field_name}", f"the robot has no joints {unknown}")
    links = [spec.ee_link] if spec.ee_link else []
    links += list(spec.gripper_links) + [n for pair in spec.disabled_collisions for n in pair]
    unknown = sorted({n for n in links if n not in link_by_name})
    if unknown:
        raise SceneLoadError("scene.robot", f"the robot has no links {unknown}")
    for name, value in spec.fixed_joint_values:
        p.resetJointState(robot, joint_by_name[name], value, physicsClientId=client)
    joints = tuple(joint_by_name[n] for n in spec.active_joints)
    limits = spec.joint_limits or tuple(urdf_limits[n] for n in spec.active_joints)
    with_geometry = [
        link for link in range(-1, p.getNumJoints(robot, physicsClientId=client))
        if p.getCollisionShapeData(robot, link, physicsClientId=client)
    ]
    disabled = {frozenset((link_by_name[a], link_by_name[b])) for a, b in spec.disabled_collisions}
    self_pairs = ()
    if spec.self_collision:
        self_pairs = tuple(
            (a, b) for a, b in itertools.combinations(with_geometry, 2)
            if frozenset((a, b)) not in disabled and parent.get(b) != a and parent.get(a) != b
        )
    names = {bid: name for name, bid in bodies.items()}
    link_names = {i: n for n, i in link_by_name.items() if n != "base"}
    world = ReplayWorld(
        client=client,
        scene=scene,
        robot=robot,
        platform=platform,
        joints=joints,
        bodies=bodies,
        link_names=link_names,
        ee_link=None if spec.ee_link is None else link_by_name[spec.ee_link],
        gripper_links=frozenset(link_by_name[n] for n in spec.gripper_links),
        self_pairs=self_pairs,
        joint_limits=tuple(spec.base_limits) + tuple(limits),
        _names=names,
        robot_links=tuple(with_geometry),
        body_links={bid: tuple(range(-1, p.getNumJoints(bid, physicsClientId=client)))
                    for bid in bodies.values()},
        _box_row={bid: row for row, bid in enumerate(bodies.values())},
        _pair_rows=tuple((with_geometry.index(a), with_geometry.index(b)) for a, b in self_pairs),
    )
    world._boxes.extend(world._body_box(bid) for bid in bodies.values())
    if spec.home or spec.base_dims:
        world.set_config(spec.vector_from_config(spec.home_config()))
    return world
