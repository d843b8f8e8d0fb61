"""The find-the-can world as plain data (no PyBullet): a cabinet with two drawers, a Panda, a can.

Geometry (metres, world frame; the Panda is bolted at the origin facing +x, on a pedestal):

- a **cabinet** of fixed boxes whose front face is at ``x = front_x`` (plus the layout jitter):
  a plinth from the floor up to the lower shelf, a middle shelf, a top panel, two sides and a
  back, which leave two slots (``lower`` and ``upper``) ``slot_height`` high and open towards the
  robot;
- a **drawer** per slot: ONE movable box, a flat tray ``drawer_thickness`` thick riding
  ``drawer_gap`` above its shelf with ``side_gap`` to each side panel. Closed, its front edge
  sticks out of the cabinet by ``lip``: that lip is what the robot grasps (the gripper pointing
  into the cabinet and down, the lip between the fingers). Opening a drawer pulls it straight
  out by its ``pull``, enough for a can standing on it to be in front of the cabinet, where it
  can be grasped from above. Only one drawer is open at a time (the abstract model's interlock):
  an open upper drawer would overhang the lower drawer's lip and a can on the lower drawer;
- the **can** (a cylinder), movable. Before it is found it is *hidden*: parked at
  :data:`HIDDEN_POSE`, under the floor where nothing can touch it, with flag ``hidden:can = True``
  (see :func:`hidden_flag`). Finding it in a drawer reveals it standing upright on that drawer,
  ``can_offset`` behind the drawer's front edge, centred across it (:func:`revealed_can_pose`).

Why the can is hidden rather than in a drawer from the start: a concrete state is one world, and
the can is found on the upper drawer in one branch and on the lower one in the other, both below
the same start state; and a drawer pulled by the robot carries nothing (only the held object moves
with the gripper). So finding the can is an observation: the outcome ``found`` of opening a drawer
*reveals* it, moving it from its placeholder onto the drawer without the robot touching it.
Replaying such a policy needs the *revealed objects* rule in ``workers.validate``: a child state
may give another pose to an object whose ``hidden:<name>`` flag is true in the node's state and
that the edge never holds, and the replay checks that it touches nothing there.

Every layout is a pure function of its parameters and seed: the seed moves the whole cabinet by up
to ``jitter`` in x and y.
"""

from __future__ import annotations

import random
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from common.concrete_state import ConcreteState, Pose
from common.scene import Body, Box, Cylinder, Scene, panda_robot

DRAWERS = ("upper", "lower")
"""The drawer names (PPDDL objects), top first."""
CAN = "can"
"""The can's body name (and PPDDL object)."""
FLOOR_Z = -0.70
"""Height of the floor's top surface."""
HIDDEN_POSE = Pose((0.8, 0.0, FLOOR_Z - 0.1))
"""Where a hidden can waits: under the floor, below the cabinet (out of reach and out of sight,
and near the scene, so that a camera framing the movable bodies frames the cabinet)."""
HIDDEN_FLAG = "hidden:{obj}"
"""Concrete-state flag: ``True`` while the object's pose is unknown (its stated pose is then
:data:`HIDDEN_POSE`, a placeholder, not a place in the scene)."""


def hidden_flag(obj: str = CAN) -> str:
    """The name of ``obj``'s hidden flag (``hidden:can``)."""
    return HIDDEN_FLAG.format(obj=obj)


def drawer_body(drawer: str) -> str:
    """Body name of a drawer (``upper`` -> ``upper_drawer``)."""
    return f"{drawer}_drawer"


@dataclass(frozen=True)
class Layout:
    """The numbers of the scene (see the module docstring)."""

    front_x: float = 0.72
    """Measured with the real Panda's joint limits: at 0.68 the lower drawer's last slide
    waypoint (its lip 0.2 m nearer and 0.15 m up) was out of reach for about half the lip
    grasps; at 0.72 and beyond every open refines on its first candidate (16 job seeds)."""
    center_y: float = 0.0
    shelf_z: float = 0.13
    """Top of the lower shelf (the plinth)."""
    slot_height: float = 0.21
    panel: float = 0.02
    """Thickness of every cabinet panel."""
    inner_half_width: float = 0.20
    inner_depth: float = 0.38
    drawer_depth: float = 0.36
    drawer_thickness: float = 0.03
    drawer_gap: float = 0.005
    side_gap: float = 0.02
    lip: float = 0.05
    pulls: tuple[tuple[str, float], ...] = (("upper", 0.15), ("lower", 0.20))
    """How far each drawer opens: enough for a top grasp of the can found on it, clear of the
    panel above (the lower drawer further, clear of the upper drawer's lip as well)."""
    can_radius: float = 0.03
    can_height: float = 0.12
    can_offset: float = 0.08
    """Distance from a drawer's front edge to the centre of the can found on it."""
    can_clearance: float = 0.002
    """Gap between a found can's bottom and its drawer's top (so it rests without penetrating)."""

    def pull(self, drawer: str) -> float:
        """How far ``drawer`` is pulled out when opened."""
        return dict(self.pulls)[drawer]

    def shelf_top(self, drawer: str) -> float:
        """Height of the shelf a drawer rides on."""
        index = DRAWERS[::-1].index(drawer)  # lower = 0, upper = 1
        return self.shelf_z + index * (self.slot_height + self.panel)

    def drawer_half_extents(self) -> tuple[float, float, float]:
        return (self.drawer_depth / 2, self.inner_half_width - self.side_gap,
                self.drawer_thickness / 2)

    def closed_drawer_pose(self, drawer: str) -> Pose:
        """A closed drawer's pose: front edge ``lip`` in front of the cabinet."""
        x = self.front_x - self.lip + self.drawer_depth / 2
        z = self.shelf_top(drawer) + self.drawer_gap + self.drawer_thickness / 2
        return Pose((x, self.center_y, z))

    def open_drawer_pose(self, drawer: str) -> Pose:
        """Where an opened drawer is meant to end (the refiners' pull target)."""
        x, y, z = self.closed_drawer_pose(drawer).position
        return Pose((x - self.pull(drawer), y, z))

    def to_plain(self) -> dict[str, Any]:
        data = {k: getattr(self, k) for k in self.__dataclass_fields__}
        data["pulls"] = [list(kv) for kv in self.pulls]
        return data

    @classmethod
    def from_plain(cls, data: Mapping[str, Any]) -> Layout:
        values = dict(data)
        values["pulls"] = tuple((str(k), float(v)) for k, v in values.get("pulls", ()))
        return cls(**values)


def jittered_layout(seed: int, jitter: float, base: Layout = Layout()) -> Layout:
    """``base`` with the cabinet moved by up to ``jitter`` in x and y (a pure function of seed)."""
    if jitter <= 0:
        return base
    rng = random.Random(f"find_the_can/{seed}")
    return replace(base, front_x=base.front_x + rng.uniform(-jitter, jitter),
                   center_y=base.center_y + rng.uniform(-jitter, jitter))


def revealed_can_pose(layout: Layout, drawer_pose: Pose) -> Pose:
    """Where a can found in a drawer at ``drawer_pose`` stands: upright on the tray, centred
    across it, ``can_offset`` behind its front edge (drawers only ever translate)."""
    x, y, z = drawer_pose.position
    front = x - layout.drawer_depth / 2
    top = z + layout.drawer_thickness / 2
    return Pose((front + layout.can_offset, y,
                 top + layout.can_clearance + layout.can_height / 2))


def cabinet_bodies(layout: Layout) -> list[Body]:
    """The fixed boxes of the cabinet."""
    t, w, d = layout.panel, layout.inner_half_width, layout.inner_depth
    x0, y = layout.front_x, layout.center_y
    top = layout.shelf_z + 2 * layout.slot_height + t  # underside of the top panel
    wood = (0.55, 0.4, 0.25, 1.0)
    cx = x0 + (d + t) / 2  # centre of the carcass in x (interior plus back panel)
    half_x = (d + t) / 2
    plinth_h = layout.shelf_z - FLOOR_Z
    middle_z = layout.shelf_z + layout.slot_height + t / 2
    side_h = top + t - layout.shelf_z
    return [
        Body("plinth", Box((half_x, w + t, plinth_h / 2)),
             Pose((cx, y, FLOOR_Z + plinth_h / 2)), color=wood),
        Body("middle_shelf", Box((d / 2, w, t / 2)), Pose((x0 + d / 2, y, middle_z)), color=wood),
        Body("top_panel", Box((half_x, w + t, t / 2)), Pose((cx, y, top + t / 2)), color=wood),
        Body("side_left", Box((half_x, t / 2, side_h / 2)),
             Pose((cx, y + w + t / 2, layout.shelf_z + side_h / 2)), color=wood),
        Body("side_right", Box((half_x, t / 2, side_h / 2)),
             Pose((cx, y - w - t / 2, layout.shelf_z + side_h / 2)), color=wood),
        Body("back_panel", Box((t / 2, w, side_h / 2)),
             Pose((x0 + d + t / 2, y, layout.shelf_z + side_h / 2)), color=wood),
    ]


def find_the_can_scene(layout: Layout = Layout()) -> Scene:
    """The scene: floor, pedestal, cabinet, the two drawers (closed) and the hidden can."""
    grey = (0.35, 0.35, 0.4, 1.0)
    bodies = [
        Body("floor", Box((1.5, 1.5, 0.01)), Pose((0.3, 0.0, FLOOR_Z - 0.01)),
             color=(0.8, 0.8, 0.8, 1)),
        # Under the robot, 6 mm below its base link (whose hull dips 4 mm under its frame).
        Body("pedestal", Box((0.12, 0.12, (-0.006 - FLOOR_Z) / 2)),
             Pose((-0.04, 0.0, (FLOOR_Z - 0.006) / 2)), color=grey),
        *cabinet_bodies(layout),
    ]
    colors = {"upper": (0.75, 0.6, 0.35, 1.0), "lower": (0.65, 0.5, 0.3, 1.0)}
    for drawer in DRAWERS:
        bodies.append(Body(drawer_body(drawer), Box(layout.drawer_half_extents()),
                           layout.closed_drawer_pose(drawer), movable=True,
                           color=colors[drawer]))
    bodies.append(Body(CAN, Cylinder(layout.can_radius, layout.can_height), HIDDEN_POSE,
                       movable=True, color=(0.85, 0.2, 0.15, 1.0)))
    return Scene(tuple(bodies), panda_robot(Pose((0.0, 0.0, 0.0))), (("name", "find_the_can"),))


def start_state(scene: Scene) -> ConcreteState:
    """Robot at home, drawers closed, the can hidden."""
    return ConcreteState.make(
        scene.robot.home_config(),
        {b.name: b.pose for b in scene.bodies if b.movable},
        flags={hidden_flag(CAN): True},
    )
