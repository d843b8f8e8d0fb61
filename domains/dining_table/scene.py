"""The dining-table scene as plain data: a mobile Panda, a kitchen counter, a dining table.

The robot is a Panda on a holonomic base (``panda_robot(mobile=True)``, its arm's base 0.30 m
up on a 0.6 x 0.5 m platform). It serves at the **counter** from base pose ``(0, 0, 0)`` (facing
+x, the counter 0.35 m ahead of it) and at the **table** from ``(0, -1.2, pi)`` (facing -x, the
table ahead of it): the same reach either way, 1.2 m apart and turned by half a turn.

On the counter: two plates (6 x 6 x 1.2 cm), two glasses (cylinders 3 cm in radius, 10 cm
tall) and a tray (52 x 6 x 1 cm, along y, gripped across its width at its centre; four slots
along it, 12 and 20 cm from its centre on either side). On the table: two place settings, a
plate and a glass each, and the spot where the tray is put down. Everything stands on a
surface 0.35 m above the floor. A layout seed shifts the items on the counter by up to
``jitter``.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from common.concrete_state import ConcreteState, Pose
from common.scene import Body, Box, Cylinder, Scene, panda_robot, yaw_quaternion

SURFACE_Z = 0.35
"""Height of the counter's and the table's tops (m)."""
BASE_Z = 0.305
"""Height of the arm's base (m): its platform (0.30 m tall, its top 1 mm under the arm) then
clears the floor by 4 mm."""
PLACES = {"counter": (0.0, 0.0, 0.0), "table": (0.0, -1.2, math.pi)}
"""Where the base stands to work at each place: (x, y, yaw)."""
PLATE = Box((0.03, 0.03, 0.006))
GLASS = Cylinder(0.03, 0.10)
TRAY = Box((0.03, 0.26, 0.005))
TRAY_SLOTS = (0.12, -0.12, 0.20, -0.20)
"""Where the k-th item put on the tray goes: metres along the tray (its y axis) from its centre."""
ITEMS = ("plate1", "glass1", "plate2", "glass2")
BROKEN_FLAG = "broken:{item}"


def shape_of(item: str) -> Box | Cylinder:
    return PLATE if item.startswith("plate") else GLASS


def resting_height(item: str) -> float:
    """Height of an item's centre above the surface it stands on."""
    shape = shape_of(item)
    return shape.half_extents[2] if isinstance(shape, Box) else shape.height / 2


@dataclass(frozen=True)
class Layout:
    """Where the items start on the counter (x, y each) and the tray's spots."""

    items: tuple[tuple[str, float, float], ...] = (
        ("plate1", 0.42, 0.24), ("glass1", 0.44, 0.10), ("plate2", 0.42, -0.24),
        ("glass2", 0.44, -0.10))
    tray_counter: tuple[float, float] = (0.62, 0.0)
    tray_table: tuple[float, float] = (-0.62, -1.2)
    settings: tuple[tuple[str, float, float], ...] = (
        ("plate1", -0.40, -1.02), ("glass1", -0.50, -0.96), ("plate2", -0.40, -1.38),
        ("glass2", -0.50, -1.44))

    def item_pose(self, item: str) -> Pose:
        for name, x, y in self.items:
            if name == item:
                return Pose((x, y, SURFACE_Z + resting_height(item)))
        raise KeyError(item)

    def setting_pose(self, item: str) -> Pose:
        for name, x, y in self.settings:
            if name == item:
                return Pose((x, y, SURFACE_Z + resting_height(item)))
        raise KeyError(item)

    def tray_pose(self, place: str) -> Pose:
        x, y = self.tray_counter if place == "counter" else self.tray_table
        return Pose((x, y, SURFACE_Z + TRAY.half_extents[2]))

    def to_plain(self) -> dict[str, Any]:
        return {"items": [list(e) for e in self.items], "tray_counter": list(self.tray_counter),
                "tray_table": list(self.tray_table),
                "settings": [list(e) for e in self.settings]}

    @classmethod
    def from_plain(cls, data: Mapping[str, Any]) -> Layout:
        def entries(key):
            return tuple((str(n), float(x), float(y)) for n, x, y in data[key])

        return cls(entries("items"), tuple(map(float, data["tray_counter"])),
                   tuple(map(float, data["tray_table"])), entries("settings"))


def jittered_layout(seed: int, jitter: float) -> Layout:
    """The nominal layout with each item on the counter moved by up to ``jitter`` in x and y."""
    rng = random.Random(seed)
    base = Layout()
    items = tuple((n, x + rng.uniform(-jitter, jitter), y + rng.uniform(-jitter, jitter))
                  for n, x, y in base.items)
    return Layout(items, base.tray_counter, base.tray_table, base.settings)


def slot_pose(k: int) -> Pose:
    """Where the k-th item put on the tray stands, in the tray's frame (its base on the tray's
    top; :func:`item_on_tray` adds the item's own height)."""
    return Pose((0.0, TRAY_SLOTS[k], TRAY.half_extents[2]))


def item_on_tray(item: str, k: int) -> Pose:
    """Item ``item``'s pose in the tray's frame in slot ``k``."""
    x, y, z = slot_pose(k).position
    return Pose((x, y, z + resting_height(item)))


def base_pose(place: str) -> Pose:
    x, y, yaw = PLACES[place]
    return Pose((x, y, BASE_Z), yaw_quaternion(yaw))


def dining_scene(layout: Layout) -> Scene:
    """The scene: the floor, the counter, the table, the items and the tray at their start."""
    wood, white = (0.55, 0.42, 0.3, 1.0), (0.95, 0.95, 0.92, 1.0)
    h = SURFACE_Z / 2
    bodies = [
        Body("floor", Box((2.0, 2.0, 0.01)), Pose((0.0, -0.6, -0.01)), color=(0.8, 0.8, 0.8, 1)),
        Body("counter", Box((0.25, 0.4, h)), Pose((0.6, 0.0, h)), color=(0.4, 0.4, 0.45, 1.0)),
        Body("table", Box((0.3, 0.4, h)), Pose((-0.65, -1.2, h)), color=wood),
        Body("tray", TRAY, layout.tray_pose("counter"), movable=True, color=(0.2, 0.3, 0.6, 1)),
    ]
    for item in ITEMS:
        color = white if item.startswith("plate") else (0.6, 0.85, 0.95, 1.0)
        bodies.append(Body(item, shape_of(item), layout.item_pose(item), movable=True,
                           color=color))
    robot = panda_robot(base_pose("counter"), mobile=True)
    return Scene(tuple(bodies), robot, (("name", "dining_table"),))


def start_state(scene: Scene) -> ConcreteState:
    """The robot at the counter, arm at home; everything where the scene has it."""
    return ConcreteState.make(scene.robot.home_config(),
                              {b.name: b.pose for b in scene.bodies if b.movable})
