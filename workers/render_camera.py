"""Where ``stamp render`` looks from: the camera that frames what a branch touches.

:func:`default_camera` frames what the branch touches (the robot along its trajectory, the
objects it moves, the bodies next to them: :func:`branch_touches`) from behind the robot's right
shoulder, looking the way the robot works, from as close as keeps all of it in the image;
:func:`camera_matrices` are the view and projection the renderer draws with.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as p

from common.concrete_state import Pose
from common.policy_file import FilePath, PolicyFile, iter_paths
from common.scene import quaternion_yaw
from workers.render_frames import branch_frames, hidden_names, load_visible
from workers.replay import ReplayWorld, load_replay_world

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class Camera:
    """A camera looking at ``target`` from ``distance`` m at ``yaw``/``pitch`` degrees.

    The angles are PyBullet's (``computeViewMatrixFromYawPitchRoll``, z up): the camera stands
    at ``target + distance * (sin(yaw) cos(pitch), -cos(yaw) cos(pitch), -sin(pitch))``, so a
    negative pitch looks down and ``yaw = heading - 90`` looks along ``heading`` (degrees from
    +x towards +y). ``fov`` is the vertical field of view in degrees.
    """

    target: tuple[float, float, float] = (0.45, 0.0, 0.1)
    distance: float = 1.6
    yaw: float = 50.0
    pitch: float = -35.0
    width: int = 320
    height: int = 240
    fov: float = 50.0

    @property
    def eye(self) -> tuple[float, float, float]:
        """Where the camera stands."""
        yaw, pitch = math.radians(self.yaw), math.radians(self.pitch)
        (tx, ty, tz), d = self.target, self.distance
        return (tx + d * math.sin(yaw) * math.cos(pitch),
                ty - d * math.cos(yaw) * math.cos(pitch), tz - d * math.sin(pitch))


def camera_matrices(camera: Camera) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The view and projection matrices (PyBullet's, column-major) the renderer draws with.

    The clip planes follow the distance: a hangar seen from 18 m must not lose its far half.
    """
    view = p.computeViewMatrixFromYawPitchRoll(
        list(camera.target), camera.distance, camera.yaw, camera.pitch, 0.0, 2
    )
    projection = p.computeProjectionMatrixFOV(
        camera.fov, camera.width / camera.height, max(0.02, camera.distance / 200.0),
        3.0 * camera.distance + 5.0,
    )
    return tuple(view), tuple(projection)


Box3 = tuple[tuple[float, float, float], tuple[float, float, float]]
"""An axis-aligned box: its low and high corners."""


SHOULDER_DEG = 30.0
"""How far (degrees) the default camera turns off the robot's heading: it looks past the
robot's right shoulder, so the arm hides less of what it reaches for."""


FIXED_PITCHES_DEG = (-35.0, -50.0, -65.0, -80.0)
"""The default camera's pitches for an arm bolted to the world, in order of preference: the
first from which nothing untouched hides what the branch touches is used..."""


TRAVELLING_PITCHES_DEG = (-60.0, -70.0, -80.0, -89.0)
"""... and for a mobile or flying robot: from higher up, over what stands around it (walls)."""


SIGHT_POINTS = 32
"""At most this many points of what the robot touches are checked for being in sight."""


FILL = 0.9
"""The largest fraction of the image's half-width and half-height what is framed may span."""


NEAR_M = 0.05
"""A body within this distance of an object the branch moves counts as near it: it is framed
too (the cabinet around a drawer, the cans around a target)."""


CONTEXT_M = 0.2
"""How far beyond the rest of what the branch touches a near body is framed (a table or a
floor is cut there)."""


MIN_DISTANCE_M = 0.5
"""The default camera's least distance to its target."""


@dataclass(frozen=True)
class Touched:
    """What a branch touches, as boxes (:func:`branch_touches`).

    ``robot``: the robot's links (a mobile robot's platform too) and the held object at each
    sampled configuration of the trajectory; ``moved``: each object the branch moves (held in
    one of its nodes, at two poses in two of them, or revealed: hidden in one and not in
    another), at each of its poses in the branch's nodes that is not a hidden placeholder;
    ``near``: the other bodies within :data:`NEAR_M` of a moved one, each cut to the box of
    the rest grown by :data:`CONTEXT_M`. ``moved_names`` and ``near_names`` name them.
    """

    robot: tuple[Box3, ...]
    moved: tuple[Box3, ...]
    near: tuple[Box3, ...]
    moved_names: frozenset[str]
    near_names: frozenset[str]

    @property
    def box(self) -> Box3:
        """The box around all of it."""
        return _union(self.robot + self.moved + self.near)

    def corners(self) -> np.ndarray:
        """Every box's 8 corners, an ``(8 k, 3)`` array."""
        boxes = np.asarray(self.robot + self.moved + self.near, dtype=float)  # (k, 2, 3)
        pick = np.array(list(itertools.product((0, 1), repeat=3)))  # (8, 3): low or high
        return boxes[:, pick, np.arange(3)].reshape(-1, 3)


def default_camera(policy: PolicyFile, width: int = 320, height: int = 240,
                   path: FilePath | None = None, world: ReplayWorld | None = None) -> Camera:
    """The camera ``stamp render`` uses without ``--camera``: from the robot's side, on what
    branch ``path`` (default: branch 0) touches (:func:`branch_touches`).

    The heading is the direction, in the ground plane, from the robot's base (where it starts
    the branch) to the centre of the objects the branch moves, or the base's yaw when nothing
    moves or that centre is above the base. The camera looks at what the branch touches along
    the heading turned :data:`SHOULDER_DEG` to the left (:func:`camera_for_box`; the robot's
    base is in that box, so the camera stands behind the robot's right shoulder), at the first
    pitch of :data:`FIXED_PITCHES_DEG` (:data:`TRAVELLING_PITCHES_DEG` for a mobile or flying
    robot) from which no body the branch neither moves nor comes near stands between the
    camera and the target, the moved objects or the robot (:data:`SIGHT_POINTS` points of it;
    when every pitch has some hidden, the one with the fewest). ``world`` is a replay world of
    the policy's scene to measure the branch in (left in some state of the branch); without
    one a world is loaded for the call.
    """
    if path is None:
        path = next(iter_paths(policy), None)
    robot = policy.scene.robot
    base = robot.base_pose
    root = policy.index[policy.root].state
    if robot.kind != "fixed" and root is not None and root.robot.base is not None:
        base = root.robot.base
    heading = quaternion_yaw(base.orientation)
    pitches = FIXED_PITCHES_DEG if robot.kind == "fixed" else TRAVELLING_PITCHES_DEG
    if path is None:
        return _starting_camera(policy, base, heading, pitches[0], width, height)
    own = world is None
    world = world or load_replay_world(policy.scene)
    try:
        touched = branch_touches(world, policy, path)
        if touched is None:
            return _starting_camera(policy, base, heading, pitches[0], width, height)
        if touched.moved:
            (lx, ly, _), (hx, hy, _) = _union(touched.moved)
            dx, dy = (lx + hx) / 2.0 - base.position[0], (ly + hy) / 2.0 - base.position[1]
            if math.hypot(dx, dy) > 0.1:
                heading = math.atan2(dy, dx)
        box, corners = touched.box, touched.corners()
        blockers = {world.bodies[b.name] for b in policy.scene.bodies
                    if b.name not in touched.moved_names | touched.near_names}
        robot_points = [_centre(b) for b in touched.robot]
        stride = max(1, math.ceil(len(robot_points) / SIGHT_POINTS))
        sights = ([_centre(box)] + [_centre(b) for b in touched.moved]
                  + robot_points[::stride])
        best = None
        for pitch in pitches:
            camera = camera_for_box(box, heading, pitch=pitch, width=width,
                                    height=height, points=corners)
            hidden = _hidden_points(world, camera.eye, sights, blockers)
            if best is None or hidden < best[0]:
                best = (hidden, camera)
            if hidden == 0:
                break
        return best[1]
    finally:
        if own:
            world.close()


def _starting_camera(policy: PolicyFile, base: Pose, heading: float, pitch: float, width: int,
                     height: int) -> Camera:
    """A camera on the robot and the movable bodies where they start (nothing is drawn)."""
    points = [base.position] + [b.pose.position for b in policy.scene.bodies if b.movable]
    box = _grow((tuple(map(min, zip(*points))), tuple(map(max, zip(*points)))), 0.3)
    return camera_for_box(box, heading, pitch=pitch, width=width, height=height)


def _hidden_points(world: ReplayWorld, eye: Sequence[float], points: Sequence[Sequence[float]],
                   blockers: set[int]) -> int:
    """How many of ``points`` a body of ``blockers`` hides from ``eye`` (the first body a ray
    from the eye meets on its way to the point)."""
    hits = p.rayTestBatch([list(eye)] * len(points), [list(q) for q in points],
                          physicsClientId=world.client)
    return sum(1 for hit in hits if hit[0] in blockers)


def _centre(box: Box3) -> tuple[float, float, float]:
    return tuple((a + b) / 2.0 for a, b in zip(*box))


def camera_for_box(box: Box3, heading: float, *, pitch: float,
                   width: int = 320, height: int = 240, fov: float = 50.0,
                   points: np.ndarray | Sequence[Sequence[float]] | None = None) -> Camera:
    """A camera at ``pitch`` degrees looking at ``box`` from behind a robot that faces
    ``heading`` (rad from +x), past its right shoulder.

    It looks along ``heading`` turned :data:`SHOULDER_DEG` to the left, at the centre of the
    box, then at a target moved across the view (never along it) so that ``points`` (default:
    the box's corners) are centred in the image; its distance is the least at which each
    point falls within :data:`FILL` of the image's half-width and half-height, and at least
    :data:`MIN_DISTANCE_M` (:func:`_fit_distance`).
    """
    low, high = box
    look = heading + math.radians(SHOULDER_DEG)
    cp, sp = math.cos(math.radians(pitch)), math.sin(math.radians(pitch))
    forward = np.array([math.cos(look) * cp, math.sin(look) * cp, sp])
    right = np.array([math.sin(look), -math.cos(look), 0.0])
    up = np.cross(right, forward)
    tan_v = math.tan(math.radians(fov) / 2.0)
    tan_h = tan_v * width / height
    if points is None:
        points = list(itertools.product(*zip(low, high)))
    pts = np.asarray(points, dtype=float).reshape(-1, 3)

    def fit(target: np.ndarray) -> float:
        return max(MIN_DISTANCE_M, _fit_distance(pts - target, forward, right, up, tan_h, tan_v))

    target = (np.asarray(low, dtype=float) + np.asarray(high, dtype=float)) / 2.0
    for _ in range(3):  # centre what is framed: move the target by its offset in the image
        distance = fit(target)
        rel = pts - (target - distance * forward)
        depth = np.maximum(rel @ forward, 1e-6)
        x, y = (rel @ right) / (depth * tan_h), (rel @ up) / (depth * tan_v)
        target = target + distance * (right * tan_h * (x.min() + x.max()) / 2.0
                                      + up * tan_v * (y.min() + y.max()) / 2.0)
    yaw = (math.degrees(look) - 90.0 + 180.0) % 360.0 - 180.0
    return Camera(tuple(float(v) for v in target), fit(target), yaw, pitch, width, height, fov)


def _fit_distance(r: np.ndarray, forward: np.ndarray, right: np.ndarray, up: np.ndarray,
                  tan_h: float, tan_v: float) -> float:
    """The least distance from which a camera looking along ``forward`` at the origin sees the
    points ``r`` (``(n, 3)``) within :data:`FILL` of its half-width and half-height: a point is
    at depth ``r.forward + d``, so it needs ``d >= |r.right| / (FILL tan_h) - r.forward``, and
    the same with ``up`` and ``tan_v``."""
    need = np.maximum(np.abs(r @ right) / (FILL * tan_h), np.abs(r @ up) / (FILL * tan_v))
    return float(np.max(need - r @ forward))


def branch_touches(world: ReplayWorld, policy: PolicyFile, path: FilePath,
                   step: float = 0.05) -> Touched | None:
    """What branch ``path`` touches as drawn, up to its first unrefined edge (:class:`Touched`),
    measured in ``world``; the trajectory is sampled every ``step`` (rad or m, max-norm) and at
    every waypoint. ``None`` when the branch draws nothing."""
    index = policy.index
    states = []
    for node_id in path.nodes:
        node = index[node_id]
        if node.state is None:
            break
        states.append(node.state)
        if node.edge is None or not node.edge.refined:
            break
    if not states:
        return None
    history: dict[str, list[Pose | None]] = {}  # per node: a pose, or None when hidden
    boxes: dict[str, list[Box3]] = {}
    moved_names: set[str] = set()
    for state in states:
        load_visible(world, state)
        hidden = hidden_names(state)
        free = dict(state.objects)
        for body in policy.scene.bodies:
            if not body.movable:
                continue
            if state.held is not None and state.held.name == body.name:
                moved_names.add(body.name)
            elif body.name in hidden:
                history.setdefault(body.name, []).append(None)
            else:
                history.setdefault(body.name, []).append(free.get(body.name, body.pose))
                boxes.setdefault(body.name, []).append(_aabb(world, world.bodies[body.name]))
    for name, seen in history.items():
        poses = [pose for pose in seen if pose is not None]
        if poses and (len(poses) < len(seen) or any(_moved(poses[0], q) for q in poses[1:])):
            moved_names.add(name)
    robot: list[Box3] = []
    for frame, _ in branch_frames(world, policy, path, step):
        world.set_config(frame.config)
        robot += [_aabb(world, world.robot, (link,)) for link in world.robot_links]
        if world.platform is not None:
            robot.append(_aabb(world, world.platform))
        if frame.held is not None:
            world.carry(frame.held, frame.carried)
            for name in (frame.held.name, *(n for n, _ in frame.carried)):
                moved_names.add(name)
                robot.append(_aabb(world, world.bodies[name]))
    if not robot:
        return None
    moved = [box for name in sorted(moved_names) for box in boxes.get(name, ())]
    reach = _grow(_union(robot + moved), CONTEXT_M)
    load_visible(world, states[0])
    hidden = hidden_names(states[0])
    near, near_names = [], set()
    for body in policy.scene.bodies:
        if body.name in moved_names or body.name in hidden:
            continue
        box = _aabb(world, world.bodies[body.name])
        cut = _intersection(box, reach)
        if cut is not None and any(_gap(box, other) <= NEAR_M for other in moved):
            near.append(cut)
            near_names.add(body.name)
    return Touched(tuple(robot), tuple(moved), tuple(near), frozenset(moved_names),
                   frozenset(near_names))


def _moved(a: Pose, b: Pose) -> bool:
    """Whether two poses differ by more than 1 mm or 0.01 rad."""
    dot = min(1.0, abs(sum(x * y for x, y in zip(a.orientation, b.orientation))))
    return math.dist(a.position, b.position) > 1e-3 or 2.0 * math.acos(dot) > 0.01


def _aabb(world: ReplayWorld, body: int, links: Sequence[int] | None = None) -> Box3:
    """The box around body ``body``'s ``links`` (default: all of them) as Bullet keeps it."""
    boxes = [p.getAABB(body, link, physicsClientId=world.client)
             for link in (links if links is not None else world.body_links.get(body, (-1,)))]
    return _union(boxes)


def _union(boxes: Sequence[Box3]) -> Box3:
    lows, highs = zip(*boxes)
    return tuple(map(min, zip(*lows))), tuple(map(max, zip(*highs)))


def _grow(box: Box3, margin: float) -> Box3:
    return tuple(v - margin for v in box[0]), tuple(v + margin for v in box[1])


def _intersection(a: Box3, b: Box3) -> Box3 | None:
    low = tuple(map(max, a[0], b[0]))
    high = tuple(map(min, a[1], b[1]))
    return None if any(lo > hi for lo, hi in zip(low, high)) else (low, high)


def _gap(a: Box3, b: Box3) -> float:
    """The distance between two boxes (0 when they meet)."""
    return math.sqrt(sum(max(0.0, bl - ah, al - bh) ** 2
                         for al, ah, bl, bh in zip(a[0], a[1], b[0], b[1])))
