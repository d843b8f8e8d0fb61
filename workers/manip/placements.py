"""Placement generators: the world poses a held object is put down at, in the order to try.

Each yields object poses (not end-effector poses) forever or until it has nothing more; the
place refiner skips poses where the object would penetrate another body and tries the rest.

- :func:`region_placements`: anywhere in a rectangular region of a surface, random yaw;
- :func:`target_placements`: at a given target pose (the structure a Keva plan builds), then
  within a tolerance of it;
- :func:`slot_placements`: at given slot centres, in their order, a few jittered poses each.

An object rests upright: a cylinder on its base, a box on the face its own z axis points away
from. ``clearance`` lifts the release pose above the surface, so the object drops a hair rather
than being pressed into it.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterator, Sequence

from common.concrete_state import Pose
from common.pick_place import Region
from common.scene import Box, Cylinder, Shape
from workers.manip.poses import yaw_turned

REGION_MARGIN = 0.005
"""Metres added to an object's footprint radius when shrinking a region to its placements."""


def footprint_radius(shape: Shape) -> float:
    """Radius of the circle an upright object covers whatever its yaw."""
    if isinstance(shape, Cylinder):
        return shape.radius
    if isinstance(shape, Box):
        return math.hypot(shape.half_extents[0], shape.half_extents[1])
    raise TypeError(f"no placement generator for a {type(shape).__name__.lower()}")


def resting_height(shape: Shape) -> float:
    """Height of an upright object's origin above the surface it rests on."""
    if isinstance(shape, Cylinder):
        return shape.height / 2
    if isinstance(shape, Box):
        return shape.half_extents[2]
    raise TypeError(f"no placement generator for a {type(shape).__name__.lower()}")


def _upright(x: float, y: float, z: float, yaw: float) -> Pose:
    return Pose((x, y, z), (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))


def region_placements(region: Region, shape: Shape, clearance: float, rng: random.Random
                      ) -> Iterator[Pose]:
    """Upright poses, centre uniform in ``region`` shrunk by the footprint, random yaw, the
    bottom ``clearance`` above the surface (forever; nothing if the region is too small)."""
    r = footprint_radius(shape) + REGION_MARGIN
    (x0, y0), (x1, y1) = region.low, region.high
    if x1 - x0 <= 2 * r or y1 - y0 <= 2 * r:
        return
    z = region.z + resting_height(shape) + clearance
    while True:
        yaw = rng.uniform(-math.pi, math.pi)
        yield _upright(rng.uniform(x0 + r, x1 - r), rng.uniform(y0 + r, y1 - r), z, yaw)


def target_placements(target: Pose, rng: random.Random, *, clearance: float = 0.0,
                      position_tol: float = 0.002, yaw_tol: float = math.radians(2.0),
                      half_turn_symmetric: bool = False) -> Iterator[Pose]:
    """``target`` lifted by ``clearance`` (and turned by 180 degrees about z too when the object
    looks the same that way round, as a box does), then forever poses within ``position_tol``
    (m, in x and y) and ``yaw_tol`` (rad) of it."""
    lifted = Pose((target.position[0], target.position[1], target.position[2] + clearance),
                  target.orientation)
    turns = (0.0, math.pi) if half_turn_symmetric else (0.0,)
    for turn in turns:
        yield yaw_turned(lifted, turn)
    while True:
        x, y, z = lifted.position
        jittered = Pose((x + rng.uniform(-position_tol, position_tol),
                         y + rng.uniform(-position_tol, position_tol), z), lifted.orientation)
        yield yaw_turned(jittered, rng.choice(turns) + rng.uniform(-yaw_tol, yaw_tol))


def slot_placements(slots: Sequence[tuple[float, float]], surface_z: float, shape: Shape,
                    clearance: float, rng: random.Random, *, per_slot: int,
                    jitter: float) -> Iterator[Pose]:
    """``per_slot`` upright poses at each slot centre in turn (within ``jitter`` m in x and y,
    random yaw), the bottom ``clearance`` above the surface at ``surface_z``."""
    z = surface_z + resting_height(shape) + clearance
    for x, y in slots:
        for _ in range(per_slot):
            yaw = rng.uniform(-math.pi, math.pi)
            yield _upright(x + rng.uniform(-jitter, jitter), y + rng.uniform(-jitter, jitter),
                           z, yaw)
