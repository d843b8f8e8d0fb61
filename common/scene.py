"""Scene specifications as plain data: bodies (primitives or URDF references) and the robot.

A :class:`Scene` is everything a worker needs to build a PyBullet world (``workers.world``) and
everything a policy file needs to be replayable on its own. It never touches PyBullet: the
coordinator and the domains' abstract side build and store scenes, only workers load them.

The robot's *configuration vector* (what motion planners search over) is the base coordinates
first, then the active joints, in the order of :attr:`RobotSpec.active_joints`:

- ``fixed`` robot: ``(q1, ..., qn)``; its base pose is ``RobotSpec.base_pose``;
- ``mobile`` robot (an arm on a planar base): ``(x, y, yaw, q1, ..., qn)``; height, roll and pitch
  come from ``base_pose``;
- ``flying`` robot (a free-flying primitive body): ``(x, y, z, yaw)``.

:meth:`RobotSpec.config_from_vector` / :meth:`RobotSpec.vector_from_config` convert between that
vector and the :class:`~common.concrete_state.RobotConfig` stored in concrete states.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

from common.concrete_state import Pose, Quat, RobotConfig, Vec3
from common.straight_motion import angle_delta

Rgba = tuple[float, float, float, float]
Limits = tuple[tuple[float, float], ...]


def _positive(owner: str, **sizes: float) -> None:
    """``ValueError`` unless every size is a positive, finite number (a body has a volume)."""
    for name, value in sizes.items():
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(f"a {owner}'s {name} must be a positive number, not {value!r}")


@dataclass(frozen=True)
class Box:
    """A box centred on its pose, with half extents (m) along its local axes."""

    half_extents: tuple[float, float, float]

    def __post_init__(self) -> None:
        if len(self.half_extents) != 3:
            raise ValueError(f"a box has 3 half extents, not {len(self.half_extents)}")
        _positive("box", **dict(zip(("x half extent", "y half extent", "z half extent"),
                                    self.half_extents)))


@dataclass(frozen=True)
class Cylinder:
    """A cylinder centred on its pose, axis along local z."""

    radius: float
    height: float

    def __post_init__(self) -> None:
        _positive("cylinder", radius=self.radius, height=self.height)


@dataclass(frozen=True)
class Sphere:
    """A sphere centred on its pose."""

    radius: float

    def __post_init__(self) -> None:
        _positive("sphere", radius=self.radius)


@dataclass(frozen=True)
class Urdf:
    """A URDF file: a path relative to ``pybullet_data`` (``"tray/traybox.urdf"``) or absolute."""

    path: str
    scale: float = 1.0

    def __post_init__(self) -> None:
        _positive("URDF body", scale=self.scale)


Shape = Box | Cylinder | Sphere | Urdf


@dataclass(frozen=True)
class Body:
    """One body of the scene. Fixed bodies never move; movable ones have a pose in the state.

    ``pose`` is the body's initial pose (for a movable body, the concrete state overrides it).
    Worlds are never stepped, so there is no mass: ``movable`` alone decides whether the collision
    engine treats the body as static.
    """

    name: str
    shape: Shape
    pose: Pose = Pose()
    movable: bool = False
    color: Rgba = (0.6, 0.6, 0.6, 1.0)


RobotKind = Literal["fixed", "mobile", "flying"]


@dataclass(frozen=True)
class RobotSpec:
    """The robot: what to load, where it stands, which joints move, which link pairs never collide.

    - ``urdf`` is a URDF reference (see :class:`Urdf`) or ``None`` for a primitive robot whose
      single body is ``shape`` (a flying robot);
    - ``active_joints`` are the planned joints (URDF joint names), ``fixed_joint_values`` pins other
      movable joints (e.g. the Panda's fingers, kept open);
    - ``ee_link`` is the link whose frame grasps are expressed in; ``gripper_links`` are the links
      a held object may touch (their pairs with the held object are not collision-checked);
    - ``disabled_collisions`` are link-name pairs excluded from self-collision: adjacent links and
      links that always touch. ``"base"`` names the root link of a primitive robot;
    - ``joint_limits`` overrides the URDF limits (``None``: use the URDF's);
    - ``base_limits`` bounds the base coordinates of a mobile ((x, y, yaw)) or flying
      ((x, y, z, yaw)) robot;
    - ``platform`` is a primitive that rides under a mobile arm at ``platform_offset`` in the base
      frame (a mobile base's chassis); its pair with the arm's root link is not checked.
    """

    name: str
    kind: RobotKind
    base_pose: Pose = Pose()
    urdf: Urdf | None = None
    shape: Shape | None = None
    active_joints: tuple[str, ...] = ()
    fixed_joint_values: tuple[tuple[str, float], ...] = ()
    joint_limits: Limits | None = None
    ee_link: str | None = None
    gripper_links: tuple[str, ...] = ()
    disabled_collisions: tuple[tuple[str, str], ...] = ()
    self_collision: bool = True
    home: tuple[float, ...] = ()
    base_limits: Limits = ()
    platform: Shape | None = None
    platform_offset: Pose = Pose()
    color: Rgba = (0.2, 0.4, 0.8, 1.0)

    def __post_init__(self) -> None:
        if (self.urdf is None) == (self.shape is None):
            raise ValueError("a robot is either a URDF or a primitive shape")
        if self.urdf is not None and not isinstance(self.urdf, Urdf):
            kind = type(self.urdf).__name__.lower()
            raise ValueError(f"a robot's urdf must be a {{\"type\": \"urdf\", ...}} reference, "
                             f"not a {kind}")
        expected = {"fixed": 0, "mobile": 3, "flying": 4}[self.kind]
        if len(self.base_limits) != expected:
            raise ValueError(f"a {self.kind} robot needs {expected} base limits")
        if self.home and len(self.home) != len(self.active_joints):
            raise ValueError("home must give one value per active joint")

    @property
    def base_dims(self) -> int:
        """Number of base coordinates at the front of the configuration vector (0, 3 or 4)."""
        return len(self.base_limits)

    @property
    def wrapped(self) -> tuple[int, ...]:
        """Indices of the configuration coordinates that are angles wrapping at ``±pi`` (the base
        yaw of a mobile or flying robot; see :mod:`common.straight_motion`)."""
        return () if self.kind == "fixed" else (self.base_dims - 1,)

    @property
    def dimension(self) -> int:
        """Length of the configuration vector."""
        return self.base_dims + len(self.active_joints)

    def config_from_vector(self, vector: Sequence[float]) -> RobotConfig:
        """The :class:`RobotConfig` of a configuration vector (see module docstring)."""
        base = self.base_from_vector(vector)
        return RobotConfig(tuple(vector[self.base_dims :]), None if base is None else Pose(*base))

    def base_from_vector(self, vector: Sequence[float]
                         ) -> tuple[Vec3, Quat] | None:
        """The base position and orientation a configuration vector gives (``None``: a robot
        bolted to the world); checks the vector's length."""
        if len(vector) != self.dimension:
            raise ValueError(f"expected {self.dimension} values, got {len(vector)}")
        if self.kind == "fixed":
            return None
        if self.kind == "mobile":
            x, y, yaw = vector[0], vector[1], vector[2]
            z = self.base_pose.position[2]
        else:
            x, y, z, yaw = vector[0], vector[1], vector[2], vector[3]
        return (x, y, z), yaw_quaternion(yaw)

    def vector_from_config(self, config: RobotConfig) -> tuple[float, ...]:
        """Inverse of :meth:`config_from_vector` (the base must be a pure yaw rotation)."""
        if self.kind == "fixed":
            return tuple(config.joints)
        if config.base is None:
            raise ValueError(f"a {self.kind} robot's configuration needs a base pose")
        x, y, z = config.base.position
        yaw = quaternion_yaw(config.base.orientation)
        base = (x, y, yaw) if self.kind == "mobile" else (x, y, z, yaw)
        return base + tuple(config.joints)

    def home_config(self) -> RobotConfig:
        """The home configuration, with the base at ``base_pose`` for a mobile or flying robot."""
        if self.kind == "fixed":
            return RobotConfig(self.home, None)
        yaw = quaternion_yaw(self.base_pose.orientation)
        x, y, z = self.base_pose.position
        base = (x, y, yaw) if self.kind == "mobile" else (x, y, z, yaw)
        return self.config_from_vector(base + tuple(self.home))


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a rotation by ``yaw`` rad about the world z axis."""
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def quaternion_yaw(q: Sequence[float]) -> float:
    """Yaw (rad, in [-pi, pi]) of a quaternion (x, y, z, w), i.e. its heading about z."""
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass(frozen=True)
class Resource:
    """Something the robot uses up as it moves (a UAV's battery), kept in a float flag of the
    concrete state.

    A straight motion between two waypoints uses ``per_metre`` for each metre its base moves
    (Euclidean, in x, y and z) plus ``per_radian`` for each radian its base yaw turns (the
    shorter way); an edge uses what its trajectory and the followed outcome's own motion use.
    An action whose schema is in ``refill`` leaves the level at ``capacity`` (the robot charges
    at the end of it). The level never goes below 0 (``stamp validate`` checks it).
    """

    flag: str
    capacity: float
    per_metre: float
    per_radian: float = 0.0
    refill: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        _positive("resource", capacity=self.capacity)
        for name in ("per_metre", "per_radian"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"a resource's {name} must be a number >= 0, not {value!r}")

    def used(self, robot: RobotSpec, path: Sequence[Sequence[float]]) -> float:
        """What the straight motions through ``path`` (configuration vectors) use."""
        if robot.kind == "fixed":
            return 0.0
        n_xyz = 2 if robot.kind == "mobile" else 3
        yaw = robot.base_dims - 1
        total = 0.0
        for a, b in zip(path, path[1:]):
            total += self.per_metre * math.dist(a[:n_xyz], b[:n_xyz])
            total += self.per_radian * abs(angle_delta(a[yaw], b[yaw]))
        return total

    def to_plain(self) -> dict:
        return {"flag": self.flag, "capacity": self.capacity, "per_metre": self.per_metre,
                "per_radian": self.per_radian, "refill": list(self.refill)}

    @classmethod
    def from_plain(cls, d: Mapping) -> Resource:
        return cls(str(d["flag"]), float(d["capacity"]), float(d["per_metre"]),
                   float(d.get("per_radian", 0.0)), tuple(str(a) for a in d.get("refill", ())))


@dataclass(frozen=True)
class Stability:
    """That what the robot builds must stand: after every release, the boxes resting on or under
    the released one (the movable boxes whose bounding boxes touch it, and theirs, transitively)
    are run for ``duration_s`` of gravity on the fixed boxes they touch, and none may move more
    than ``tolerance_m`` (``stamp validate``; ``workers.stability`` runs the physics)."""

    duration_s: float = 1.0
    tolerance_m: float = 0.005

    def __post_init__(self) -> None:
        _positive("stability check", duration_s=self.duration_s, tolerance_m=self.tolerance_m)

    def to_plain(self) -> dict:
        return {"duration_s": self.duration_s, "tolerance_m": self.tolerance_m}

    @classmethod
    def from_plain(cls, d: Mapping) -> Stability:
        return cls(float(d["duration_s"]), float(d["tolerance_m"]))


@dataclass(frozen=True)
class Scene:
    """A world: named bodies and one robot. Body names are unique and never ``"robot"``.
    ``resources`` are what the robot uses up as it moves (:class:`Resource`); ``stability``, when
    set, asks that what it builds stands (:class:`Stability`)."""

    bodies: tuple[Body, ...]
    robot: RobotSpec
    metadata: tuple[tuple[str, str], ...] = field(default=())
    resources: tuple[Resource, ...] = ()
    stability: Stability | None = None

    def __post_init__(self) -> None:
        names = [b.name for b in self.bodies]
        if len(set(names)) != len(names):
            raise ValueError("body names must be unique")
        if "robot" in names:
            raise ValueError("'robot' is reserved for the robot")

    def body(self, name: str) -> Body:
        """The body called ``name``; ``KeyError`` if none."""
        for b in self.bodies:
            if b.name == name:
                return b
        raise KeyError(name)

    @property
    def movable_names(self) -> tuple[str, ...]:
        """Names of the movable bodies, in scene order."""
        return tuple(b.name for b in self.bodies if b.movable)

    def digest(self) -> str:
        """A stable hash of the whole scene (equal scenes, equal digests, in any process): the
        key workers cache worlds by, so a job can name its scene instead of carrying it."""
        cached = self.__dict__.get("_digest")
        if cached is None:
            text = json.dumps(self.to_plain(), sort_keys=True, separators=(",", ":"))
            cached = hashlib.blake2b(text.encode(), digest_size=12).hexdigest()
            object.__setattr__(self, "_digest", cached)  # a cache, not a field
        return cached

    def to_plain(self) -> dict:
        """JSON-ready dict (the policy file's ``scene``); inverse of :meth:`from_plain`."""
        data = {
            "bodies": [_body_to_plain(b) for b in self.bodies],
            "robot": _robot_to_plain(self.robot),
            "metadata": [list(kv) for kv in self.metadata],
        }
        if self.resources:
            data["resources"] = [r.to_plain() for r in self.resources]
        if self.stability is not None:
            data["stability"] = self.stability.to_plain()
        return data

    @classmethod
    def from_plain(cls, data: Mapping) -> Scene:
        """Rebuild a scene written by :meth:`to_plain`."""
        return cls(
            tuple(body_from_plain(b) for b in data["bodies"]),
            robot_from_plain(data["robot"]),
            tuple((k, v) for k, v in data.get("metadata", ())),
            tuple(Resource.from_plain(r) for r in data.get("resources", ())),
            None if data.get("stability") is None else Stability.from_plain(data["stability"]),
        )


# -- plain-data conversion ----------------------------------------------------------------------


def shape_to_plain(shape: Shape) -> dict:
    """``{"type": "box", ...}`` form of a shape."""
    if isinstance(shape, Box):
        return {"type": "box", "half_extents": list(shape.half_extents)}
    if isinstance(shape, Cylinder):
        return {"type": "cylinder", "radius": shape.radius, "height": shape.height}
    if isinstance(shape, Sphere):
        return {"type": "sphere", "radius": shape.radius}
    if isinstance(shape, Urdf):
        return {"type": "urdf", "path": shape.path, "scale": shape.scale}
    raise TypeError(f"unknown shape {shape!r}")


def shape_from_plain(data: Mapping) -> Shape:
    """Inverse of :func:`shape_to_plain`."""
    kind = data["type"]
    if kind == "box":
        return Box(tuple(data["half_extents"]))  # type: ignore[arg-type]
    if kind == "cylinder":
        return Cylinder(data["radius"], data["height"])
    if kind == "sphere":
        return Sphere(data["radius"])
    if kind == "urdf":
        return Urdf(data["path"], data.get("scale", 1.0))
    raise ValueError(f"unknown shape type {kind!r}")


def _body_to_plain(b: Body) -> dict:
    return {
        "name": b.name,
        "shape": shape_to_plain(b.shape),
        "pose": b.pose.to_list(),
        "movable": b.movable,
        "color": list(b.color),
    }


def body_from_plain(d: Mapping) -> Body:
    """A body of :meth:`Scene.to_plain`'s form (``KeyError``/``ValueError`` if malformed)."""
    return Body(
        d["name"],
        shape_from_plain(d["shape"]),
        Pose.from_list(d["pose"]),
        d["movable"],
        tuple(d["color"]),  # type: ignore[arg-type]
    )


def _robot_to_plain(r: RobotSpec) -> dict:
    return {
        "name": r.name,
        "kind": r.kind,
        "base_pose": r.base_pose.to_list(),
        "urdf": None if r.urdf is None else shape_to_plain(r.urdf),
        "shape": None if r.shape is None else shape_to_plain(r.shape),
        "active_joints": list(r.active_joints),
        "fixed_joint_values": [list(kv) for kv in r.fixed_joint_values],
        "joint_limits": None if r.joint_limits is None else [list(lim) for lim in r.joint_limits],
        "ee_link": r.ee_link,
        "gripper_links": list(r.gripper_links),
        "disabled_collisions": [list(p) for p in r.disabled_collisions],
        "self_collision": r.self_collision,
        "home": list(r.home),
        "base_limits": [list(lim) for lim in r.base_limits],
        "platform": None if r.platform is None else shape_to_plain(r.platform),
        "platform_offset": r.platform_offset.to_list(),
        "color": list(r.color),
    }


def robot_from_plain(d: Mapping) -> RobotSpec:
    """A robot of :meth:`Scene.to_plain`'s form (``KeyError``/``ValueError`` if malformed)."""
    def limits(v):
        return tuple((float(lo), float(hi)) for lo, hi in v)

    urdf = d.get("urdf")
    return RobotSpec(
        name=d["name"],
        kind=d["kind"],
        base_pose=Pose.from_list(d["base_pose"]),
        urdf=None if urdf is None else shape_from_plain(urdf),  # type: ignore[arg-type]
        shape=None if d.get("shape") is None else shape_from_plain(d["shape"]),
        active_joints=tuple(d["active_joints"]),
        fixed_joint_values=tuple((n, float(v)) for n, v in d["fixed_joint_values"]),
        joint_limits=None if d.get("joint_limits") is None else limits(d["joint_limits"]),
        ee_link=d.get("ee_link"),
        gripper_links=tuple(d.get("gripper_links", ())),
        disabled_collisions=tuple((a, b) for a, b in d.get("disabled_collisions", ())),
        self_collision=d.get("self_collision", True),
        home=tuple(d.get("home", ())),
        base_limits=limits(d.get("base_limits", ())),
        platform=None if d.get("platform") is None else shape_from_plain(d["platform"]),
        platform_offset=Pose.from_list(d.get("platform_offset", Pose().to_list())),
        color=tuple(d.get("color", (0.2, 0.4, 0.8, 1.0))),  # type: ignore[arg-type]
    )


# -- robots -------------------------------------------------------------------------------------

PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
PANDA_HOME = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
PANDA_TUCK = (0.0, -0.62, 0.0, -1.37, 0.0, 0.75, 0.785)
"""The arm held up over its base while a mobile Panda drives (``workers.manip.drive``): upright,
the elbow bent, the gripper pointing down 0.17 m ahead of ``panda_link0`` and 0.76 m above it.
Every link's bounding box stays within 0.27 m ahead of and behind ``panda_link0``'s axis and
0.14 m to its sides (measured in PyBullet), so over the default platform (0.6 x 0.5 m) the
robot's footprint is the platform's; its top is about 1.06 m above the base."""
PANDA_JOINT_LIMITS: Limits = (
    (-2.8973, 2.8973),
    (-1.7628, 1.7628),
    (-2.8973, 2.8973),
    (-3.0718, -0.0698),
    (-2.8973, 2.8973),
    (-0.0175, 3.7525),
    (-2.8973, 2.8973),
)
"""The real Franka Panda's joint ranges (rad, Franka's datasheet). ``pybullet_data``'s URDF
allows more on every joint (e.g. joint 1 to ±2.9671, joint 4 up to 0, joint 6 from -0.0873), so
trajectories planned within it could leave the real arm's range."""
PANDA_GRIPPER_LINKS = ("panda_hand", "panda_leftfinger", "panda_rightfinger")
# Adjacent links (parent and child in the kinematic tree, with the massless panda_link8 collapsed so
# that panda_link7 and panda_hand are adjacent). Measured on 2,000 random configurations: these are
# the only pairs of the pybullet_data Panda that touch in every configuration; everything else
# (e.g. link5-link7, ~10% of random configurations) is a real collision of the collision hulls.
PANDA_DISABLED_COLLISIONS = (
    ("panda_link0", "panda_link1"),
    ("panda_link1", "panda_link2"),
    ("panda_link2", "panda_link3"),
    ("panda_link3", "panda_link4"),
    ("panda_link4", "panda_link5"),
    ("panda_link5", "panda_link6"),
    ("panda_link6", "panda_link7"),
    ("panda_link7", "panda_hand"),
    ("panda_hand", "panda_leftfinger"),
    ("panda_hand", "panda_rightfinger"),
)


def panda_robot(
    base_pose: Pose = Pose(),
    *,
    mobile: bool = False,
    base_limits: Limits = ((-2.0, 2.0), (-2.0, 2.0), (-math.pi, math.pi)),
    finger_width: float = 0.04,
    platform_half_extents: tuple[float, float, float] = (0.3, 0.25, 0.15),
) -> RobotSpec:
    """A Franka Panda (``franka_panda/panda.urdf`` from pybullet_data), bolted or on a mobile base.

    The fingers are pinned open at ``finger_width`` (m each) and not planned. The end-effector
    frame is ``panda_grasptarget`` (between the fingertips). A mobile Panda rides on a box
    platform centred under the arm whose top face is 1 mm below the arm's base height (the
    bottom of ``panda_link0``, whose URDF frame the base pose is: PyBullet's base pose is the
    inertial frame, 5 cm higher, which ``workers.world`` and ``workers.replay`` account for);
    ``base_pose`` then gives the base height and the initial (x, y, yaw). :data:`PANDA_TUCK` is
    the arm's configuration for driving.
    """
    platform = None
    offset = Pose()
    if mobile:
        hx, hy, hz = platform_half_extents
        platform = Box((hx, hy, hz))
        offset = Pose((0.0, 0.0, -hz - 0.001))
    return RobotSpec(
        name="panda",
        kind="mobile" if mobile else "fixed",
        base_pose=base_pose,
        urdf=Urdf("franka_panda/panda.urdf"),
        active_joints=PANDA_JOINTS,
        joint_limits=PANDA_JOINT_LIMITS,
        fixed_joint_values=(
            ("panda_finger_joint1", finger_width),
            ("panda_finger_joint2", finger_width),
        ),
        ee_link="panda_grasptarget",
        gripper_links=PANDA_GRIPPER_LINKS,
        disabled_collisions=PANDA_DISABLED_COLLISIONS,
        self_collision=True,
        home=PANDA_HOME,
        base_limits=base_limits if mobile else (),
        platform=platform,
        platform_offset=offset,
    )


def uav_robot(
    base_pose: Pose = Pose((0.0, 0.0, 1.0)),
    *,
    base_limits: Limits = ((-5.0, 5.0), (-5.0, 5.0), (0.1, 3.0), (-math.pi, math.pi)),
    half_extents: tuple[float, float, float] = (0.2, 0.2, 0.05),
) -> RobotSpec:
    """A free-flying UAV for inspection: one box body, configuration (x, y, z, yaw)."""
    return RobotSpec(
        name="uav",
        kind="flying",
        base_pose=base_pose,
        shape=Box(half_extents),
        self_collision=False,
        base_limits=base_limits,
        color=(0.9, 0.5, 0.1, 1.0),
    )
