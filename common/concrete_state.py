"""The concrete (geometric) state of a STAMP problem, and its canonical form.

A :class:`ConcreteState` is what a policy-tree node stores next to its abstract state: the robot's
configuration, the poses of the movable objects, the held object with its grasp, and the discrete
flags a domain needs (``crushed``, ``broken``, ``charge``...). It is plain, immutable data: no
PyBullet here (``common/`` never imports it); ``workers.world.set_state`` puts one into a simulator.

Conventions (shared with PyBullet and the policy file):

- positions are metres in the world frame; quaternions are ``(x, y, z, w)``;
- ``objects`` holds the poses of the movable objects that are **not** held; the held object's pose
  follows from the robot configuration and the grasp, so storing it would be redundant;
- a grasp is the pose of the object in the end-effector frame:
  ``T_world_obj = T_world_ee * grasp``.

Canonical form (what "equal states" means when the coordinator merges policy-tree nodes):
every float is snapped to a grid and compared as an integer count of grid steps:

- joint values and yaw-free base values: steps of :data:`JOINT_TOL` (1e-4 rad, or m for a prismatic
  joint);
- positions: steps of :data:`POSITION_TOL` (1e-4 m);
- quaternions: normalised, then snapped to steps of :data:`QUAT_TOL` (1e-4 per component, about
  2e-4 rad) and the sign fixed so that the first non-zero of ``(w, x, y, z)`` is positive (``q`` and
  ``-q`` are the same rotation and get the same canonical form); the grid representative of a
  quaternion is therefore only unit to within ~2e-4;
- float flags: steps of :data:`FLAG_TOL`; bool, int and str flags are kept as they are;
- objects and flags are sorted by name.

Two states with the same canonical key are the same node. States whose values differ by less than
half a grid step *usually* share the key, but no rounding scheme can guarantee it for all pairs (two
values 1e-9 apart can straddle a grid boundary): merging is an optimisation, a missed merge only
costs a duplicate refinement. :meth:`ConcreteState.digest` is the stable cross-process hash of the
canonical key (Python's own ``hash`` of strings changes from process to process).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import msgpack

JOINT_TOL = 1e-4
"""Grid step for joint values (rad or m) and planar base coordinates in the canonical form."""
POSITION_TOL = 1e-4
"""Grid step for positions (m) in the canonical form."""
QUAT_TOL = 1e-4
"""Grid step for each (normalised) quaternion component in the canonical form."""
FLAG_TOL = 1e-4
"""Grid step for float-valued flags (e.g. a charge level) in the canonical form."""

WIRE_VERSION = 1
"""Version field written by :meth:`ConcreteState.to_msgpack`; readers reject other versions."""

FlagValue = bool | int | float | str
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

_IDENTITY_QUAT: Quat = (0.0, 0.0, 0.0, 1.0)


def _snap(value: float, step: float) -> int:
    """Number of grid steps nearest to ``value`` (symmetric: ``_snap(-v) == -_snap(v)``)."""
    return round(value / step)  # an int: round() of a float without digits


def _named_items(items: Sequence[tuple[object, object]], kind: str) -> tuple:
    """``items`` as ``(str name, value)`` pairs sorted by name; ``ValueError`` on a name given
    twice. Pairs that come sorted (as every wire form writes them) are not sorted again."""
    out = tuple([(n if type(n) is str else str(n), v) for n, v in items])
    if len(out) > 1:
        names = [n for n, _ in out]
        if names != sorted(names) or len(set(names)) != len(names):
            out = tuple(sorted(out, key=lambda item: item[0]))
            names = [n for n, _ in out]
            if len(set(names)) != len(names):
                raise ValueError(f"duplicate {kind} name in {names}")
    return out


def canonical_quaternion(q: Sequence[float]) -> tuple[int, int, int, int]:
    """Integer grid form of a rotation: normalised, snapped to :data:`QUAT_TOL`, sign fixed.

    Returned in ``(x, y, z, w)`` order like the input. A quaternion that is already a grid
    representative (every component a multiple of :data:`QUAT_TOL` to 1e-9, norm within
    ``4 * QUAT_TOL`` of 1, as :meth:`Pose.canonical` makes them) is taken as it is: renormalising
    it could move a component by a grid step and break ``key(canonical(s)) == key(s)``.
    Raises ``ValueError`` for a zero or non-finite quaternion.
    """
    x, y, z, w = (float(c) for c in q)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if norm == 0.0 or not math.isfinite(norm):
        raise ValueError(f"not a rotation quaternion: {tuple(q)!r}")
    steps = [c / QUAT_TOL for c in (x, y, z, w)]
    if abs(norm - 1.0) <= 4 * QUAT_TOL and all(abs(s - round(s)) < 1e-5 for s in steps):
        snapped = [int(round(s)) for s in steps]
    else:
        snapped = [_snap(c / norm, QUAT_TOL) for c in (x, y, z, w)]
    # Sign convention: first non-zero of (w, x, y, z) positive. Snapping is symmetric, so q and -q
    # snap to negated grids and end up identical here.
    for c in (snapped[3], snapped[0], snapped[1], snapped[2]):
        if c != 0:
            if c < 0:
                snapped = [-s for s in snapped]
            break
    return (snapped[0], snapped[1], snapped[2], snapped[3])


@dataclass(frozen=True)
class Pose:
    """A rigid transform: ``position`` (x, y, z) in metres and ``orientation`` (x, y, z, w)."""

    position: Vec3 = (0.0, 0.0, 0.0)
    orientation: Quat = _IDENTITY_QUAT

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", tuple(map(float, self.position)))
        object.__setattr__(self, "orientation", tuple(map(float, self.orientation)))
        if len(self.position) != 3 or len(self.orientation) != 4:
            raise ValueError(f"a pose needs 3 position and 4 quaternion values, got {self!r}")

    def canonical_key(self) -> tuple[int, ...]:
        """Integer grid form: 3 position steps then 4 quaternion steps (see module docstring)."""
        return tuple(_snap(v, POSITION_TOL) for v in self.position) + canonical_quaternion(
            self.orientation
        )

    def canonical(self) -> Pose:
        """The grid representative of this pose (idempotent; same key as ``self``)."""
        key = self.canonical_key()
        return Pose(
            tuple(k * POSITION_TOL for k in key[:3]),  # type: ignore[arg-type]
            tuple(k * QUAT_TOL for k in key[3:]),  # type: ignore[arg-type]
        )

    def to_list(self) -> list[float]:
        """``[px, py, pz, qx, qy, qz, qw]``: the wire and policy-file form."""
        return [*self.position, *self.orientation]

    @classmethod
    def from_list(cls, values: Sequence[float]) -> Pose:
        """Inverse of :meth:`to_list`."""
        if len(values) != 7:
            raise ValueError(f"a pose is 7 numbers, got {len(values)}")
        return cls(tuple(values[:3]), tuple(values[3:]))  # type: ignore[arg-type]

    def compose(self, other: Pose) -> Pose:
        """The transform ``self * other``: ``other`` given in the frame this pose places,
        expressed in this pose's parent frame."""
        rotated = _rotate(self.orientation, other.position)
        position = tuple(a + r for a, r in zip(self.position, rotated))
        return Pose(position, _quat_multiply(self.orientation, other.orientation))  # type: ignore[arg-type]


def _quat_multiply(a: Sequence[float], b: Sequence[float]) -> Quat:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def _rotate(q: Sequence[float], v: Sequence[float]) -> Vec3:
    x, y, z, _ = _quat_multiply(_quat_multiply(q, (v[0], v[1], v[2], 0.0)),
                                (-q[0], -q[1], -q[2], q[3]))
    return (x, y, z)


@dataclass(frozen=True)
class RobotConfig:
    """Where the robot is: its active joint values and, for a mobile or flying robot, its base pose.

    ``joints`` are in the order of the robot spec's ``active_joints``. ``base`` is ``None`` for a
    robot bolted to the world (its base pose is then part of the scene, not of the state).
    """

    joints: tuple[float, ...] = ()
    base: Pose | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "joints", tuple(map(float, self.joints)))

    def canonical_key(self) -> tuple:
        """Joint steps of :data:`JOINT_TOL`, then the base pose key (or ``None``)."""
        joints = tuple([round(v / JOINT_TOL) for v in self.joints])  # _snap, inlined
        return (joints, None if self.base is None else self.base.canonical_key())

    def canonical(self) -> RobotConfig:
        """The grid representative of this configuration."""
        joints = tuple(_snap(v, JOINT_TOL) * JOINT_TOL for v in self.joints)
        return RobotConfig(joints, None if self.base is None else self.base.canonical())


@dataclass(frozen=True)
class HeldObject:
    """The object in the gripper and its grasp: the object's pose in the end-effector frame."""

    name: str
    grasp: Pose


@dataclass(frozen=True)
class Resting:
    """That an object rests on another one (``on``: a glass on a tray), and its pose in that
    object's frame, so that it moves with it."""

    on: str
    pose: Pose


def riders_of(resting: Mapping[str, Resting], name: str) -> tuple[tuple[str, Pose], ...]:
    """The objects resting on ``name`` directly or through others (``resting``: object ->
    :class:`Resting`, without cycles), each with its pose in ``name``'s frame; sorted."""
    out = []
    for item in sorted(resting):
        pose, current = resting[item].pose, resting[item].on
        while current != name and current in resting and current != item:
            pose = resting[current].pose.compose(pose)
            current = resting[current].on
        if current == name:
            out.append((item, pose))
    return tuple(out)


def _canonical_flag(value: FlagValue) -> FlagValue:
    if isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return _snap(value, FLAG_TOL) * FLAG_TOL
    raise TypeError(f"flag values are bool, int, float or str, got {type(value).__name__}")


def _flag_key(value: FlagValue) -> tuple[str, object]:
    # The type tag keeps True, 1 and 1.0 apart (they are equal in Python, not as flags).
    if isinstance(value, bool):
        return ("b", value)
    if isinstance(value, int):
        return ("i", value)
    if isinstance(value, float):
        return ("f", _snap(value, FLAG_TOL))
    return ("s", value)


@dataclass(frozen=True)
class ConcreteState:
    """A concrete state: robot configuration, free object poses, held object, domain flags.

    ``objects`` and ``flags`` are tuples of ``(name, value)`` sorted by name (a hashable, ordered
    mapping); build a state with :meth:`make` from ordinary dicts. Dataclass equality is exact;
    use :meth:`canonical_key` / :meth:`digest` to decide whether two states are "the same node".
    """

    robot: RobotConfig
    objects: tuple[tuple[str, Pose], ...] = ()
    held: HeldObject | None = None
    flags: tuple[tuple[str, FlagValue], ...] = field(default=())
    resting: tuple[tuple[str, Resting], ...] = ()

    def __post_init__(self) -> None:
        objects = _named_items(self.objects, "object")
        flags = _named_items(self.flags, "flag")
        resting = _named_items(self.resting, "resting object")
        for _, value in flags:
            _canonical_flag(value)  # type check
        if self.held is not None and any(n == self.held.name for n, _ in objects):
            raise ValueError(f"held object {self.held.name!r} must not also have a free pose")
        object.__setattr__(self, "objects", objects)
        object.__setattr__(self, "flags", flags)
        object.__setattr__(self, "resting", resting)
        if resting:
            self._check_resting()

    def _check_resting(self) -> None:
        """Supports form no cycle; the held object rests on nothing; an object carried (resting,
        through its supports, on the held one) has no free pose, any other resting one has."""
        held = None if self.held is None else self.held.name
        supports = {name: r.on for name, r in self.resting}
        free = {n for n, _ in self.objects}
        for name in supports:
            if name == held:
                raise ValueError(f"the held object {name!r} cannot rest on {supports[name]!r}")
            seen, current = {name}, supports[name]
            while current in supports:
                if current in seen:
                    raise ValueError(f"{name!r} rests on itself through {sorted(seen)}")
                seen.add(current)
                current = supports[current]
            carried = current == held
            if carried and name in free:
                raise ValueError(f"{name!r} rests on the held {held!r}: it has no free pose")
            if not carried and name not in free:
                raise ValueError(f"{name!r} rests on {supports[name]!r}, which is not held, "
                                 "but has no free pose")

    @classmethod
    def make(
        cls,
        robot: RobotConfig,
        objects: Mapping[str, Pose] | None = None,
        held: HeldObject | None = None,
        flags: Mapping[str, FlagValue] | None = None,
    ) -> ConcreteState:
        """Build a state from plain mappings (sorted here)."""
        return cls(robot, tuple((objects or {}).items()), held, tuple((flags or {}).items()))

    # -- access ---------------------------------------------------------------------------------
    def object_pose(self, name: str) -> Pose:
        """Pose of a free (not held) object; ``KeyError`` if it has none."""
        for n, pose in self.objects:
            if n == name:
                return pose
        raise KeyError(name)

    def flag(self, name: str, default: FlagValue | None = None) -> FlagValue | None:
        """Value of a domain flag, or ``default``."""
        for n, value in self.flags:
            if n == name:
                return value
        return default

    def carried(self) -> tuple[tuple[str, Pose], ...]:
        """The objects that ride with the held one (resting on it, or on one that does), each
        with its pose in the held object's frame; sorted by name."""
        if self.held is None or not self.resting:
            return ()
        return riders_of(dict(self.resting), self.held.name)

    def picked(self, name: str, grasp: Pose, robot: RobotConfig) -> ConcreteState:
        """The state after the gripper takes free object ``name`` with ``grasp`` (the robot at
        ``robot``): it rests on nothing any more, and what rests on it rides along (its free
        pose dropped, its resting kept)."""
        riders = {n for n, _ in riders_of(dict(self.resting), name)}
        objects = tuple((n, p) for n, p in self.objects if n != name and n not in riders)
        resting = tuple((n, r) for n, r in self.resting if n != name)
        return ConcreteState(robot, objects, HeldObject(name, grasp), self.flags, resting)

    def released(self, pose: Pose, robot: RobotConfig, on: tuple[str, Pose] | None = None
                 ) -> ConcreteState:
        """The state after the gripper lets go of its object at world ``pose`` (the robot at
        ``robot``): what rode on it gets its free pose back (still resting on it), and the
        object rests on ``on`` (a support's name and the object's pose in its frame), if given."""
        if self.held is None:
            raise ValueError("nothing is held")
        free = dict(self.objects) | {self.held.name: pose}
        free |= {n: pose.compose(rel) for n, rel in self.carried()}
        resting = tuple(self.resting) + ((self.held.name, Resting(*on)),) if on else self.resting
        return ConcreteState(robot, tuple(free.items()), None, self.flags, resting)

    # -- canonical form ---------------------------------------------------------------------------
    def canonical_key(self) -> tuple:
        """Hashable integer/str form; equal keys mean the same node (see module docstring).
        Computed once per state (the DAG looks nodes up by it)."""
        cached = self.__dict__.get("_key")
        if cached is None:
            held = None if self.held is None else (self.held.name,
                                                   self.held.grasp.canonical_key())
            cached = (
                self.robot.canonical_key(),
                tuple((n, p.canonical_key()) for n, p in self.objects),
                held,
                tuple((n, _flag_key(v)) for n, v in self.flags),
            )
            if self.resting:  # absent otherwise: the keys of states without it stay as they were
                cached += (tuple((n, r.on, r.pose.canonical_key()) for n, r in self.resting),)
            object.__setattr__(self, "_key", cached)  # a cache, not a field
        return cached

    def canonical(self) -> ConcreteState:
        """The grid representative: every float snapped, so ``canonical()`` is idempotent."""
        held = (
            None if self.held is None else HeldObject(self.held.name, self.held.grasp.canonical())
        )
        return ConcreteState(
            self.robot.canonical(),
            tuple((n, p.canonical()) for n, p in self.objects),
            held,
            tuple((n, _canonical_flag(v)) for n, v in self.flags),
            tuple((n, Resting(r.on, r.pose.canonical())) for n, r in self.resting),
        )

    def digest(self) -> str:
        """Stable hex hash (BLAKE2b, 128 bits) of :meth:`canonical_key`, equal across processes."""
        packed = msgpack.packb(self.canonical_key(), use_bin_type=True)
        return hashlib.blake2b(packed, digest_size=16).hexdigest()

    # -- wire form ------------------------------------------------------------------------------
    def to_plain(self) -> dict:
        """JSON- and msgpack-ready dict (floats kept as they are; the policy file uses this)."""
        robot = self.robot
        data = {
            "v": WIRE_VERSION,
            "joints": list(robot.joints),
            "base": None if robot.base is None else robot.base.to_list(),
            "objects": [[n, p.to_list()] for n, p in self.objects],
            "held": None if self.held is None else [self.held.name, self.held.grasp.to_list()],
            "flags": [[n, v] for n, v in self.flags],
        }
        if self.resting:
            data["resting"] = [[n, r.on, r.pose.to_list()] for n, r in self.resting]
        return data

    @classmethod
    def from_plain(cls, data: Mapping) -> ConcreteState:
        """Inverse of :meth:`to_plain`; ``ValueError`` on an unknown version."""
        if data.get("v") != WIRE_VERSION:
            raise ValueError(f"unsupported concrete-state version {data.get('v')!r}")
        base = data["base"]
        held = data["held"]
        return cls(
            RobotConfig(tuple(data["joints"]), None if base is None else Pose.from_list(base)),
            tuple((n, Pose.from_list(p)) for n, p in data["objects"]),
            None if held is None else HeldObject(held[0], Pose.from_list(held[1])),
            tuple((n, v) for n, v in data["flags"]),
            tuple((n, Resting(str(on), Pose.from_list(pose)))
                  for n, on, pose in data.get("resting", ())),
        )

    def to_msgpack(self) -> bytes:
        """Bytes for the wire; floats travel as float64, so the round trip is exact."""
        return msgpack.packb(self.to_plain(), use_bin_type=True)

    @classmethod
    def from_msgpack(cls, payload: bytes) -> ConcreteState:
        """Inverse of :meth:`to_msgpack`."""
        return cls.from_plain(msgpack.unpackb(payload, raw=False))
