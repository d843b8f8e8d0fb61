"""The hangar as plain data (no PyBullet): an aircraft of primitives, inspection spots round it,
a charging dock, and the UAV.

Geometry (metres, world frame, floor at z = 0): a light aircraft with its nose along +x, centred
near the origin (the seed shifts it by up to ``jitter`` in x and y): a fuselage cylinder
(7 m long, 0.6 m radius, axis 1.5 m up), wings 9 m across, engines under them, a tail plane and a
fin. Hangar walls bound the flight volume (:data:`BOUNDS`). The spots stand on an ellipse round
the aircraft, 2.2 m up, each looking at the aircraft's centre: spot ``i`` at angle
``2 pi i / n`` from the nose, anticlockwise seen from above, named after the part it looks at
(:func:`spot_names`). The dock is a pad in a corner; the UAV starts on it.

A UAV's concrete state: its base (x, y, z, yaw) at a spot's or the dock's hover pose, and the
flags ``battery`` (the charge, a :class:`~common.scene.Resource` of capacity 1), ``fault`` (the
spot whose part was found faulty, ``""`` until then) and ``notified``.
"""

from __future__ import annotations

import math
import random
from typing import Any

from common.concrete_state import ConcreteState, Pose, RobotConfig
from common.scene import Body, Box, Cylinder, Resource, Scene, uav_robot, yaw_quaternion

DOCK = "dock"
SUPERVISOR = "supervisor"
BATTERY_FLAG, FAULT_FLAG, NOTIFIED_FLAG = "battery", "fault", "notified"
BOUNDS = ((-8.0, 8.0), (-7.5, 7.5), (0.2, 4.5), (-math.pi, math.pi))
"""The UAV's configuration limits: the hangar's inside, less a margin, and yaw."""
SPOT_RADII = (5.6, 6.0)
"""Half axes (x, y) of the ellipse the spots stand on."""
SPOT_HEIGHT = 2.2
DOCK_POSITION = (-7.0, -6.5)
"""The pad's centre (x, y)."""
PAD_TOP = 0.3
HOVER_OVER_PAD = 0.15
"""How high above the pad the UAV rests (its body's centre)."""
TURN_PER_METRE = 0.02
"""A turn of one radian uses what this many metres of flight use (the battery's ``per_radian``
as a fraction of its ``per_metre``)."""

_COMPASS = ((0, "nose"), (45, "left_forward"), (90, "left_wing"), (135, "left_aft"),
            (180, "tail"), (225, "right_aft"), (270, "right_wing"), (315, "right_forward"))


def spot_names(n: int) -> tuple[str, ...]:
    """The spots' names, in angle order: the part each looks at (unique for 3 to 8 spots)."""
    names = []
    for i in range(n):
        angle = 360.0 * i / n
        names.append(min(_COMPASS, key=lambda c: min(abs(c[0] - angle),
                                                     360 - abs(c[0] - angle)))[1])
    if len(set(names)) != n:
        raise ValueError(f"no distinct names for {n} spots")
    return tuple(names)


def spot_pose(n: int, i: int, centre: tuple[float, float]) -> tuple[float, float, float, float]:
    """Hover configuration (x, y, z, yaw) of spot ``i`` of ``n``: facing the aircraft."""
    theta = 2.0 * math.pi * i / n
    x = centre[0] + SPOT_RADII[0] * math.cos(theta)
    y = centre[1] + SPOT_RADII[1] * math.sin(theta)
    yaw = math.atan2(centre[1] - y, centre[0] - x)
    return (x, y, SPOT_HEIGHT, yaw)


def dock_pose() -> tuple[float, float, float, float]:
    return (*DOCK_POSITION, PAD_TOP + HOVER_OVER_PAD, math.pi / 4)


def _aircraft(cx: float, cy: float) -> list[Body]:
    white, grey = (0.92, 0.92, 0.95, 1.0), (0.55, 0.58, 0.62, 1.0)
    along_x = (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4))  # cylinder axis -> x
    return [
        Body("fuselage", Cylinder(0.6, 7.0), Pose((cx, cy, 1.5), along_x), color=white),
        Body("wings", Box((0.9, 4.5, 0.08)), Pose((cx + 0.4, cy, 1.25)), color=white),
        Body("left_engine", Cylinder(0.35, 1.5), Pose((cx + 0.7, cy + 2.2, 0.9), along_x),
             color=grey),
        Body("right_engine", Cylinder(0.35, 1.5), Pose((cx + 0.7, cy - 2.2, 0.9), along_x),
             color=grey),
        Body("tail_plane", Box((0.5, 1.7, 0.06)), Pose((cx - 3.2, cy, 1.75)), color=white),
        Body("fin", Box((0.6, 0.06, 0.8)), Pose((cx - 3.2, cy, 2.6)), color=white),
        Body("gear", Box((0.15, 0.15, 0.45)), Pose((cx + 2.5, cy, 0.45)), color=grey),
    ]


def _hangar() -> list[Body]:
    wall = (0.75, 0.75, 0.78, 1.0)
    return [
        Body("floor", Box((9.0, 8.5, 0.05)), Pose((0.0, 0.0, -0.05)), color=(0.6, 0.6, 0.62, 1)),
        Body("wall_back", Box((0.1, 8.5, 2.5)), Pose((-8.6, 0.0, 2.5)), color=wall),
        Body("wall_left", Box((9.0, 0.1, 2.5)), Pose((0.0, 8.1, 2.5)), color=wall),
        Body("wall_right", Box((9.0, 0.1, 2.5)), Pose((0.0, -8.1, 2.5)), color=wall),
        Body("dock_pad", Box((0.4, 0.4, PAD_TOP / 2)), Pose((*DOCK_POSITION, PAD_TOP / 2)),
             color=(0.2, 0.6, 0.3, 1.0)),
    ]


def hangar_scene(n: int, seed: int, jitter: float, range_m: float
                 ) -> tuple[Scene, dict[str, Any]]:
    """The scene and the refiners' layout (``spots``: name -> hover configuration, ``dock``)."""
    rng = random.Random(f"aircraft/{seed}")
    centre = (rng.uniform(-jitter, jitter), rng.uniform(-jitter, jitter))
    names = spot_names(n)
    spots = {name: spot_pose(n, i, centre) for i, name in enumerate(names)}
    dock = dock_pose()
    robot = uav_robot(Pose(dock[:3], yaw_quaternion(dock[3])), base_limits=BOUNDS,
                      half_extents=(0.25, 0.25, 0.06))
    battery = Resource(BATTERY_FLAG, 1.0, 1.0 / range_m, TURN_PER_METRE / range_m, ("charge",))
    scene = Scene(tuple(_aircraft(*centre) + _hangar()), robot,
                  (("name", "aircraft_inspection"), ("seed", str(seed)), ("spots", str(n))),
                  (battery,))
    layout = {"spots": {k: list(v) for k, v in spots.items()}, "dock": list(dock)}
    return scene, layout


def start_state(scene: Scene, battery: float) -> ConcreteState:
    """The UAV on its dock with ``battery`` charge, no fault found, nobody notified."""
    config: RobotConfig = scene.robot.config_from_vector(dock_pose())
    return ConcreteState(robot=config, flags=((BATTERY_FLAG, float(battery)), (FAULT_FLAG, ""),
                                              (NOTIFIED_FLAG, False)))
