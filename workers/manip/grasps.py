"""Grasp generators: where the end effector goes to take an object, and from which side.

A grasp is a :class:`GraspSample`: the end effector's world pose at the grasp (the Panda's
``panda_grasptarget`` frame: ``z`` the approach, the fingers closing along ``y``) and the
approach direction. Generators yield samples forever in the order worth trying; the pick
refiner stops at the first that works.

- **Cylinders** (cans, glasses), :func:`cylinder_grasps`: four top grasps, then side grasps by
  how far their heading turns from the robot's side (the 12 families of
  ``common.pick_place.GRASP_FAMILIES``, each jittered), then random ones.
- **Boxes** (planks, plates, trays), :func:`box_grasps`: for each face the gripper can come at
  (not from below), the fingers closing across each of the face's two directions that fits
  between them (``opening`` less :data:`FINGER_CLEARANCE` on each side), the wrist either way
  round: the most downward approaches first, then sides by heading from the robot; each at the
  face's centre, then at random points along the face. The fingertips stop
  :data:`SURFACE_CLEARANCE` short of the far face (they reach :data:`FINGERTIP_REACH` beyond the
  grasp frame), so a thin plank is pinched from above without the fingers touching what it lies
  on.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from common import pick_place as spec
from common.concrete_state import Pose
from common.refinement import ActionRef
from common.scene import Box, Cylinder, Shape
from workers.manip.poses import axes, quaternion_from_axes

TOP_GRASP_DEPTH = 0.025
"""How far below an object's top the fingertip centre goes in a top grasp (m), at most."""
SIDE_GRASP_MIN_HEIGHT = 0.07
"""Lowest height above a can's bottom for a side grasp (the hand is 7 cm thick and the wrist
behind it thicker)."""
JITTER = math.radians(10.0)
"""Largest random change of a cylinder grasp family's angle."""
FINGERTIP_REACH = 0.0112
"""How far the Panda's fingertips reach beyond ``panda_grasptarget`` along the approach (m;
measured from the finger links' collision boxes)."""
FINGER_CLEARANCE = 0.005
"""Free space (m) left between each open finger and the object's side."""
SURFACE_CLEARANCE = 0.001
"""Gap (m) between the fingertips and the plane of the face opposite the approach."""
FROM_BELOW = 0.3
"""Approaches whose world z component exceeds this come from below: never tried."""


@dataclass(frozen=True)
class GraspSample:
    """A grasp to try: its family (``top`` / ``side``), the end-effector's world pose at the
    grasp, and the approach direction (unit vector, world frame, gripper towards the object)."""

    family: str
    ee: Pose
    approach: tuple[float, float, float]


GraspSampler = Callable[[ActionRef, Pose, Shape, tuple[float, float], random.Random],
                        Iterator[GraspSample]]
"""``grasps(action, object_pose, shape, robot_xy, rng)``: the grasps a pick tries, in order (a
domain may restrict them by the action's symbols, e.g. a trajectory standing for a sector)."""


def _frame(x: Sequence[float], z: Sequence[float]) -> tuple[float, float, float, float]:
    """The orientation whose x axis is ``x`` and approach (z) axis ``z``; y = z cross x."""
    return quaternion_from_axes(x, tuple(np.cross(z, x)), z)


# -- cylinders -------------------------------------------------------------------------------------


def top_grasp(can: Pose, cylinder: Cylinder, yaw: float) -> GraspSample:
    """Gripper pointing down over the can, its x axis at heading ``yaw`` (the fingers close
    along y, 90 degrees clockwise of it)."""
    x = (math.cos(yaw), math.sin(yaw), 0.0)
    z = (0.0, 0.0, -1.0)
    cx, cy, cz = can.position
    depth = min(TOP_GRASP_DEPTH, cylinder.height / 2)
    ee = Pose((cx, cy, cz + cylinder.height / 2 - depth), _frame(x, z))
    return GraspSample("top", ee, z)


def side_grasp(can: Pose, cylinder: Cylinder, direction: float) -> GraspSample:
    """Gripper horizontal, approaching the can's axis along heading ``direction``."""
    z = (math.cos(direction), math.sin(direction), 0.0)
    x = (0.0, 0.0, 1.0)
    cx, cy, cz = can.position
    bottom = cz - cylinder.height / 2
    height = min(max(cz, bottom + SIDE_GRASP_MIN_HEIGHT), bottom + cylinder.height - 0.01)
    return GraspSample("side", Pose((cx, cy, height), _frame(x, z)), z)


def cylinder_grasps(can: Pose, cylinder: Cylinder, robot_xy: Sequence[float],
                    rng: random.Random) -> Iterator[GraspSample]:
    """Every family once (jittered), then random grasps forever.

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


# -- boxes -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BoxGraspFamily:
    """One way to take a box: the box axis the gripper comes along (``face``: 0, 1 or 2, and
    ``sign``: from the +axis face or the -axis face), the axis the fingers close across
    (``closing``), and ``flip``: the wrist turned by 180 degrees."""

    face: int
    sign: int
    closing: int
    flip: bool


def box_families(box: Box, orientation: Sequence[float], opening: float
                 ) -> list[BoxGraspFamily]:
    """Every family whose fingers fit around the box and whose approach is not from below."""
    r = axes(orientation)
    out = []
    for face in range(3):
        for sign in (1, -1):
            approach = -sign * r[:, face]
            if approach[2] > FROM_BELOW:
                continue
            for closing in range(3):
                width = 2 * box.half_extents[closing]
                if closing == face or width > opening - 2 * FINGER_CLEARANCE:
                    continue
                out += [BoxGraspFamily(face, sign, closing, flip) for flip in (False, True)]
    return out


def box_grasp(pose: Pose, box: Box, family: BoxGraspFamily, offset: float = 0.0
              ) -> GraspSample:
    """The grasp of ``family`` on a box at ``pose``, ``offset`` metres from the face's centre
    along the face's third axis (the hand's x axis)."""
    r = axes(pose.orientation)
    h = box.half_extents
    approach = -family.sign * r[:, family.face]
    closing = r[:, family.closing] * (-1 if family.flip else 1)
    along = 3 - family.face - family.closing
    thickness = 2 * h[family.face]
    depth = min(TOP_GRASP_DEPTH, h[family.face],
                thickness - SURFACE_CLEARANCE - FINGERTIP_REACH)
    centre = np.asarray(pose.position, dtype=float)
    point = (centre - approach * (h[family.face] - depth) + r[:, along] * offset)
    x = np.cross(closing, approach)  # y = z cross x is then the closing axis
    family_name = "top" if approach[2] < -0.7 else "side"
    return GraspSample(family_name, Pose(tuple(point), _frame(tuple(x), tuple(approach))),
                       tuple(float(a) for a in approach))


def box_grasps(pose: Pose, box: Box, robot_xy: Sequence[float], rng: random.Random,
               opening: float) -> Iterator[GraspSample]:
    """The box-grasp generator (see the module docstring); nothing if no family fits."""
    families = box_families(box, pose.orientation, opening)
    if not families:
        return
    heading = math.atan2(pose.position[1] - robot_xy[1], pose.position[0] - robot_xy[0])
    toward = np.array((math.cos(heading), math.sin(heading), 0.0))
    r = axes(pose.orientation)

    def rank(f: BoxGraspFamily) -> tuple[float, float]:
        approach = -f.sign * r[:, f.face]
        return (round(approach[2], 3), -float(np.dot(approach, toward)))

    rng.shuffle(families)
    families.sort(key=rank)
    for family in families:
        yield box_grasp(pose, box, family)
    while True:
        family = rng.choice(families)
        along = 3 - family.face - family.closing
        room = max(0.0, box.half_extents[along] - 0.02)
        yield box_grasp(pose, box, family, rng.uniform(-room, room))


def default_grasps(action: ActionRef, pose: Pose, shape: Shape, robot_xy: tuple[float, float],
                   rng: random.Random, opening: float = 0.08) -> Iterator[GraspSample]:
    """:func:`cylinder_grasps` or :func:`box_grasps` by the object's shape, whatever the
    action; ``TypeError`` for a shape with no generator (spheres, meshes)."""
    if isinstance(shape, Cylinder):
        return cylinder_grasps(pose, shape, robot_xy, rng)
    if isinstance(shape, Box):
        return box_grasps(pose, shape, robot_xy, rng, opening)
    raise TypeError(f"no grasp generator for a {type(shape).__name__.lower()}")
