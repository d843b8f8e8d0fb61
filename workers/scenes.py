"""Reference scenes for tests and benchmarks, built as plain data (no PyBullet import here).

- :func:`cluttered_table` : a Panda at the edge of a table with a divider and ~20 boxes, the
  motion-planning benchmark scene;
- :func:`mobile_table` : the same table reached by a Panda on a mobile base;
- :func:`box_world` : pillars and a wall with a window, for the free-flying UAV.

Every layout is a pure function of its seed.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from common.concrete_state import Pose
from common.scene import Body, Box, Scene, panda_robot, uav_robot, yaw_quaternion

TABLE_TOP_Z = 0.0
"""Height of the table's top surface; the fixed Panda's base stands at this height."""


@dataclass(frozen=True)
class TableLayout:
    """Geometry of the table scenes (metres, world frame)."""

    table_center: tuple[float, float] = (0.6, 0.0)
    table_half: tuple[float, float] = (0.35, 0.6)
    table_thickness: float = 0.04
    table_height: float = 0.7
    divider_half: tuple[float, float, float] = (0.25, 0.01, 0.15)
    box_gap: float = 0.01


def _table_bodies(layout: TableLayout, *, pedestal: bool) -> list[Body]:
    cx, cy = layout.table_center
    hx, hy = layout.table_half
    t = layout.table_thickness
    floor_z = TABLE_TOP_Z - layout.table_height
    wood = (0.55, 0.4, 0.25, 1.0)
    bodies = [
        Body(
            "floor",
            Box((3.0, 3.0, 0.01)),
            Pose((0.0, 0.0, floor_z - 0.01)),
            color=(0.8, 0.8, 0.8, 1),
        ),
        Body("table", Box((hx, hy, t / 2)), Pose((cx, cy, TABLE_TOP_Z - t / 2)), color=wood),
    ]
    leg_h = (layout.table_height - t) / 2
    for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        pos = (cx + sx * (hx - 0.03), cy + sy * (hy - 0.03), floor_z + leg_h)
        bodies.append(Body(f"table_leg{i}", Box((0.02, 0.02, leg_h)), Pose(pos), color=wood))
    dx, dy, dz = layout.divider_half
    bodies.append(
        Body(
            "divider", Box((dx, dy, dz)), Pose((cx, cy, TABLE_TOP_Z + dz)), color=(0.3, 0.3, 0.3, 1)
        )
    )
    if pedestal:
        # Under the robot, 6 mm below its base link (whose hull dips 4 mm under its frame).
        ph = layout.table_height / 2 - 0.003
        bodies.append(
            Body("pedestal", Box((0.12, 0.12, ph)), Pose((-0.04, 0.0, TABLE_TOP_Z - 0.006 - ph)))
        )
    return bodies


def _random_boxes(layout: TableLayout, n_boxes: int, rng: random.Random) -> list[Body]:
    """``n_boxes`` non-overlapping boxes on the table, either side of the divider, in reach."""
    cx, cy = layout.table_center
    hx, hy = layout.table_half
    dx, dy, _ = layout.divider_half
    placed: list[tuple[float, float, float]] = []  # (x, y, bounding radius)
    bodies: list[Body] = []
    attempts = 0
    while len(bodies) < n_boxes:
        attempts += 1
        if attempts > 100_000:
            raise RuntimeError(f"could not place {n_boxes} boxes on the table")
        half = (rng.uniform(0.02, 0.04), rng.uniform(0.02, 0.04), rng.uniform(0.03, 0.08))
        r = math.hypot(half[0], half[1])
        x = rng.uniform(cx - hx + r + 0.02, min(cx + hx, 0.85) - r)
        y = rng.uniform(cy - hy + r, cy + hy - r)
        gap = layout.box_gap
        if abs(x - cx) < dx + r + gap and abs(y - cy) < dy + r + gap:
            continue  # on the divider
        if any(math.hypot(x - px, y - py) < r + pr + gap for px, py, pr in placed):
            continue
        placed.append((x, y, r))
        yaw = rng.uniform(-math.pi, math.pi)
        hue = rng.random()
        color = (0.3 + 0.7 * hue, 0.3 + 0.5 * (1 - hue), 0.4, 1.0)
        bodies.append(
            Body(
                f"box{len(bodies):02d}",
                Box(half),
                Pose((x, y, TABLE_TOP_Z + half[2]), yaw_quaternion(yaw)),
                movable=True,
                color=color,
            )
        )
    return bodies


def cluttered_table(seed: int = 0, n_boxes: int = 20, layout: TableLayout = TableLayout()) -> Scene:
    """A fixed Panda at the table's near edge, a divider across the table, ``n_boxes`` boxes.

    The robot's base is at the origin facing +x, level with the table top; the table spans
    x in [0.25, 0.95], y in [-0.6, 0.6]; the divider (30 cm high) runs along y = 0 for
    x in [0.35, 0.85]; boxes (4-8 cm wide, 6-16 cm tall, movable) sit in reach on both sides.
    """
    rng = random.Random(seed)
    bodies = _table_bodies(layout, pedestal=True) + _random_boxes(layout, n_boxes, rng)
    robot = panda_robot(Pose((0.0, 0.0, TABLE_TOP_Z)))
    return Scene(tuple(bodies), robot, (("name", "cluttered_table"), ("seed", str(seed))))


def mobile_table(seed: int = 0, n_boxes: int = 8, layout: TableLayout = TableLayout()) -> Scene:
    """The table with fewer boxes and a Panda on a mobile base starting 0.8 m behind it."""
    rng = random.Random(seed)
    bodies = _table_bodies(layout, pedestal=False) + _random_boxes(layout, n_boxes, rng)
    robot = panda_robot(
        Pose((-0.8, 0.0, TABLE_TOP_Z)),
        mobile=True,
        base_limits=((-1.5, 1.8), (-1.5, 1.5), (-math.pi, math.pi)),
        platform_half_extents=(0.3, 0.25, (layout.table_height - 0.01) / 2),
    )
    return Scene(tuple(bodies), robot, (("name", "mobile_table"), ("seed", str(seed))))


def box_world(seed: int = 0, n_pillars: int = 8) -> Scene:
    """A 6 x 6 x 3 m room: floor, a wall across y = 0 with a 0.8 m window, random pillars.

    The UAV starts at (-2, -2, 1); the window (x in [0.6, 1.4], z in [1.0, 1.8]) is the only
    way between the two halves of the room.
    """
    rng = random.Random(seed)
    grey = (0.7, 0.7, 0.75, 1.0)
    bodies = [
        Body("floor", Box((3.0, 3.0, 0.01)), Pose((0.0, 0.0, -0.01)), color=(0.8, 0.8, 0.8, 1)),
        # The wall, in four pieces around the window.
        Body("wall_left", Box((1.8, 0.05, 1.5)), Pose((-1.2, 0.0, 1.5)), color=grey),
        Body("wall_right", Box((0.8, 0.05, 1.5)), Pose((2.2, 0.0, 1.5)), color=grey),
        Body("wall_low", Box((0.4, 0.05, 0.5)), Pose((1.0, 0.0, 0.5)), color=grey),
        Body("wall_high", Box((0.4, 0.05, 0.6)), Pose((1.0, 0.0, 2.4)), color=grey),
    ]
    for i in range(n_pillars):
        while True:
            x, y = rng.uniform(-2.6, 2.6), rng.uniform(-2.6, 2.6)
            if abs(y) > 0.5 and math.hypot(x + 2.0, y + 2.0) > 0.8:
                break
        r = rng.uniform(0.1, 0.3)
        bodies.append(Body(f"pillar{i}", Box((r, r, 1.5)), Pose((x, y, 1.5)), color=grey))
    robot = uav_robot(
        Pose((-2.0, -2.0, 1.0)),
        base_limits=((-2.8, 2.8), (-2.8, 2.8), (0.2, 2.8), (-math.pi, math.pi)),
    )
    return Scene(tuple(bodies), robot, (("name", "box_world"), ("seed", str(seed))))
