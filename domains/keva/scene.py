"""The Keva workcell as plain data: a Panda at a table, two feeder spots, the planks.

The robot's base is at the origin facing +x, level with the table top (z = 0), as in the other
table domains. A person puts each plank down, lying flat along x, at one of two **feeder**
spots, ``a`` (to the robot's left) or ``b`` (to its right); the robot builds the structure with
its frame centred at ``build_xy`` on the table. Planks that have not arrived yet are *hidden*
(flag ``hidden:<plank>`` true) at placeholder poses on the floor far behind the robot, out of
its reach: where they will appear is not known until the place before them has its outcome.

The scene asks ``stamp validate`` to check that the structure stands after every placement
(``common.scene.Stability``: 1 s of gravity, no plank moving more than 5 mm).

A layout seed shifts the build spot and the feeders by up to ``jitter`` in x and y.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from common.concrete_state import ConcreteState, Pose
from common.scene import Body, Box, Scene, Stability, panda_robot
from domains.keva.structure import PLANK_BOX, Structure

FEEDERS = ("a", "b")
"""The feeder spots, in the order of their probabilities (``a`` the likelier)."""
HIDDEN_FLAG = "hidden:{plank}"
WOOD = (0.85, 0.68, 0.45, 1.0)
TABLE_HALF = (0.35, 0.5, 0.02)
TABLE_CENTRE = (0.5, 0.0)
FLOOR_Z = -0.70
PLACEHOLDER_X = -1.1
"""Where planks not arrived yet wait, on the floor behind the robot (x)."""


def plank_name(i: int) -> str:
    """Body name of the ``i``-th plank placed (0-based): ``plank01``, ``plank02``..."""
    return f"plank{i + 1:02d}"


@dataclass(frozen=True)
class Layout:
    """Where things are: the structure frame's origin on the table and the feeder spots."""

    build_xy: tuple[float, float] = (0.52, 0.0)
    feeder_xy: tuple[tuple[str, float, float], ...] = (("a", 0.40, 0.28), ("b", 0.40, -0.28))

    def build_frame(self) -> Pose:
        """The structure frame: on the table top at ``build_xy``, z up."""
        return Pose((self.build_xy[0], self.build_xy[1], 0.0))

    def feeder_pose(self, feeder: str) -> Pose:
        """A plank put down at ``feeder``: lying flat along x, on the table."""
        for name, x, y in self.feeder_xy:
            if name == feeder:
                return Pose((x, y, PLANK_BOX.half_extents[2]))
        raise KeyError(feeder)

    def to_plain(self) -> dict[str, Any]:
        return {"build_xy": list(self.build_xy),
                "feeder_xy": [list(entry) for entry in self.feeder_xy]}

    @classmethod
    def from_plain(cls, data: Mapping[str, Any]) -> Layout:
        return cls(tuple(float(v) for v in data["build_xy"]),
                   tuple((str(n), float(x), float(y)) for n, x, y in data["feeder_xy"]))


def jittered_layout(seed: int, jitter: float) -> Layout:
    """The nominal layout with the build spot and each feeder moved by up to ``jitter``."""
    rng = random.Random(seed)
    base = Layout()

    def shift(x: float, y: float) -> tuple[float, float]:
        return x + rng.uniform(-jitter, jitter), y + rng.uniform(-jitter, jitter)

    feeders = tuple((name, *shift(x, y)) for name, x, y in base.feeder_xy)
    return Layout(shift(*base.build_xy), feeders)


def placeholder_pose(i: int) -> Pose:
    """Where plank ``i`` waits before it arrives (on the floor, out of reach)."""
    return Pose((PLACEHOLDER_X, -0.6 + 0.03 * i, FLOOR_Z + PLANK_BOX.half_extents[2] + 0.001))


def keva_scene(n: int, layout: Layout) -> Scene:
    """The workcell with ``n`` planks at their placeholders."""
    grey = (0.5, 0.5, 0.55, 1.0)
    bodies = [
        Body("floor", Box((1.6, 1.6, 0.01)), Pose((0.0, 0.0, FLOOR_Z - 0.01)),
             color=(0.8, 0.8, 0.8, 1)),
        Body("table", Box(TABLE_HALF), Pose((*TABLE_CENTRE, -TABLE_HALF[2])),
             color=(0.55, 0.42, 0.3, 1)),
        Body("pedestal", Box((0.12, 0.12, 0.347)), Pose((-0.04, 0.0, -0.353)), color=grey),
    ]
    bodies += [Body(plank_name(i), PLANK_BOX, placeholder_pose(i), movable=True, color=WOOD)
               for i in range(n)]
    return Scene(robot=panda_robot(), bodies=tuple(bodies), stability=Stability())


def start_state(scene: Scene, n: int, layout: Layout) -> ConcreteState:
    """The robot at home, the first plank at feeder ``a``, the others hidden."""
    objects = {plank_name(0): layout.feeder_pose("a")}
    objects |= {plank_name(i): placeholder_pose(i) for i in range(1, n)}
    flags = {HIDDEN_FLAG.format(plank=plank_name(i)): True for i in range(1, n)}
    return ConcreteState.make(scene.robot.home_config(), objects, flags=flags)


def targets(structure: Structure, n: int, layout: Layout) -> list[Pose]:
    """World target poses of the first ``n`` planks of ``structure``."""
    frame = layout.build_frame()
    return [structure.plank_pose(i, frame) for i in range(n)]


def yaw_of(pose: Pose) -> float:
    """Heading of a pose's x axis in the world's x-y plane."""
    x, y, z, w = pose.orientation
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
