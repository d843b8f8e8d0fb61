"""The abstract side of the pick-and-place refiners, as plain data (no PyBullet).

What the coordinator and a domain's abstract side need to know about the geometric refiners of
``workers.manip.pick_place``, without loading them:

- the action schemas they refine, with the role of each argument (:data:`PICK`, :data:`PLACE`):
  ``pick(can, grasp, traj)`` and ``place(can, pose, traj)``;
- the outcomes of each ground action with their probabilities and abstract effects
  (:func:`outcomes`): a pick of a *delicate* can is ``ok`` (the can is held) or ``crushed`` (the
  can is held and crushed: flag ``crushed:<can>`` is true in the concrete successor); any other
  pick, and every place, has the single outcome ``ok``;
- each schema's generator domain size (:func:`domain_size`), for the p/c estimate;
- the problem-level parameters the refiners read (:class:`PickPlaceParams`: delicate cans,
  placement regions and which pose symbol means which region);
- the failure facts they report: ``(obstructs <traj> <body>)`` for each movable body that the
  best attempted motion of ``<traj>`` (including its end configuration) runs into.

The default abstract effects (``(holding c)``, ``(handempty)``, ``(at c pose)``, ``(crushed c)``)
are a suggestion for the domains' PPDDL; a domain that spells its atoms differently passes its own
effects to the policy file. :func:`pick_place_scene` builds a small table scene (a Panda, cans as
cylinders, a bin) and :func:`example_problem` a two-step problem on it (can1 into the bin).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from common.concrete_state import ConcreteState, Pose
from common.problem import Goal, GoalCondition
from common.refinement import ActionRef, Effect, GroundOutcome, PathStep
from common.scene import Body, Box, Cylinder, Scene, panda_robot

CRUSHED_FLAG = "crushed:{can}"
"""Name of the concrete-state flag set by the ``crushed`` outcome of a pick (``crushed:can1``)."""
OBSTRUCTS = "(obstructs {traj} {body})"
"""Failure fact: movable ``body`` is in the way of every motion tried for ``traj``."""


@dataclass(frozen=True)
class ActionSpec:
    """An action schema the refiners implement: argument roles, size of its generator domain.

    ``parameters`` are role names in argument order (a ground action's args bind them);
    ``domain_size`` is the number of distinct candidates the generator is counted as having (the
    paper's estimate: grasps times trajectories per grasp), used as the refinement cost ``c`` of
    one unrefined action in the p/c priority.
    """

    schema: str
    parameters: tuple[str, ...]
    domain_size: int
    description: str = ""

    def bind(self, action: ActionRef) -> dict[str, str]:
        """Role -> symbol for a ground action of this schema; ``ValueError`` on a mismatch."""
        if action.schema != self.schema or len(action.args) != len(self.parameters):
            raise ValueError(
                f"{action.name} is not a ground {self.schema}({', '.join(self.parameters)})"
            )
        return dict(zip(self.parameters, action.args))


GRASP_FAMILIES = 12
"""Grasp families per can: 4 top grasps (gripper yaw every 90 degrees) and 8 side grasps
(approach direction every 45 degrees); the pick generator tries each once (jittered), then draws
fresh random grasps."""

PICK = ActionSpec(
    "pick",
    ("can", "grasp", "traj"),
    domain_size=GRASP_FAMILIES,
    description="grasp a can (top or side grasp), approach it along a planned motion, lift it",
)
PLACE_SAMPLES = 10
"""Placement poses the place generator is counted as having per region."""
PLACE = ActionSpec(
    "place",
    ("can", "pose", "traj"),
    domain_size=PLACE_SAMPLES,
    description="carry the held can above a free pose of a region, lower it, release, retreat",
)
SPECS: Mapping[str, ActionSpec] = {"pick": PICK, "place": PLACE}


@dataclass(frozen=True)
class Region:
    """Where cans may be placed: can centres within ``low``..``high`` (x, y, world frame) on a
    surface whose top is at height ``z``."""

    name: str
    low: tuple[float, float]
    high: tuple[float, float]
    z: float

    def contains(self, position: Sequence[float], tol: float = 1e-6) -> bool:
        """Whether a point's (x, y) lies within the region's bounds."""
        x, y = position[0], position[1]
        return (self.low[0] - tol <= x <= self.high[0] + tol
                and self.low[1] - tol <= y <= self.high[1] + tol)


@dataclass(frozen=True)
class PickPlaceParams:
    """Problem-level parameters of the pick-and-place refiners (plain data, in the job).

    - ``delicate``: cans whose pick may crush them, with probability ``crush_probability``;
    - ``regions``: placement regions; ``pose_regions`` maps a pose symbol of ``place`` to a region
      name; a symbol not listed means ``default_region``;
    - ``approach_distance``: metres between pre-grasp and grasp (along the approach axis), and
      between a placement and the pose above it;
    - ``lift_height``: metres the can is lifted after a grasp;
    - ``place_clearance``: metres above the surface a can is released at (it never touches the
      surface while held, so releasing is not a collision).
    """

    regions: tuple[Region, ...]
    delicate: tuple[str, ...] = ()
    crush_probability: float = 0.2
    pose_regions: tuple[tuple[str, str], ...] = ()
    default_region: str = "table"
    approach_distance: float = 0.08
    lift_height: float = 0.08
    place_clearance: float = 0.002

    def __post_init__(self) -> None:
        if not 0.0 < self.crush_probability < 1.0:
            raise ValueError("crush_probability must be in (0, 1)")
        names = [r.name for r in self.regions]
        if self.default_region not in names:
            raise ValueError(f"default region {self.default_region!r} not among {names}")
        for symbol, region in self.pose_regions:
            if region not in names:
                raise ValueError(f"pose {symbol!r} maps to unknown region {region!r}")

    def region(self, name: str) -> Region:
        """The region called ``name``."""
        for r in self.regions:
            if r.name == name:
                return r
        raise KeyError(name)

    def region_for_pose(self, symbol: str) -> Region:
        """The region a ``place`` pose symbol stands for."""
        return self.region(dict(self.pose_regions).get(symbol, self.default_region))

    def to_plain(self) -> dict[str, Any]:
        return {
            "regions": [
                {"name": r.name, "low": list(r.low), "high": list(r.high), "z": r.z}
                for r in self.regions
            ],
            "delicate": list(self.delicate),
            "crush_probability": self.crush_probability,
            "pose_regions": [list(kv) for kv in self.pose_regions],
            "default_region": self.default_region,
            "approach_distance": self.approach_distance,
            "lift_height": self.lift_height,
            "place_clearance": self.place_clearance,
        }

    @classmethod
    def from_plain(cls, data: Mapping[str, Any]) -> PickPlaceParams:
        return cls(
            regions=tuple(
                Region(r["name"], tuple(r["low"]), tuple(r["high"]), float(r["z"]))  # type: ignore[arg-type]
                for r in data["regions"]
            ),
            delicate=tuple(data.get("delicate", ())),
            crush_probability=float(data.get("crush_probability", 0.2)),
            pose_regions=tuple((s, r) for s, r in data.get("pose_regions", ())),
            default_region=data.get("default_region", "table"),
            approach_distance=float(data.get("approach_distance", 0.08)),
            lift_height=float(data.get("lift_height", 0.08)),
            place_clearance=float(data.get("place_clearance", 0.002)),
        )


def outcomes(action: ActionRef, params: PickPlaceParams) -> tuple[GroundOutcome, ...]:
    """The abstract outcomes of a ground pick or place, with probabilities and default effects."""
    spec = SPECS.get(action.schema)
    if spec is None:
        raise ValueError(f"no pick-and-place action {action.schema!r}")
    role = spec.bind(action)
    can = role["can"]
    if spec is PICK:
        ok = Effect(add=(f"(holding {can})",), delete=("(handempty)",))
        if can not in params.delicate:
            return (GroundOutcome("ok", 1.0, ok),)
        crushed = Effect(add=(f"(holding {can})", f"(crushed {can})"), delete=("(handempty)",))
        c = params.crush_probability
        return (GroundOutcome("ok", 1.0 - c, ok), GroundOutcome("crushed", c, crushed))
    placed = Effect(add=(f"(at {can} {role['pose']})", "(handempty)"), delete=(f"(holding {can})",))
    return (GroundOutcome("ok", 1.0, placed),)


def domain_size(action: ActionRef) -> int:
    """Generator domain size of a ground pick or place (the p/c refinement-cost estimate)."""
    return SPECS[action.schema].domain_size


# -- a small scene --------------------------------------------------------------------------------

CAN_RADIUS = 0.03
CAN_HEIGHT = 0.12
TABLE_CENTER = (0.6, 0.0)
TABLE_HALF = (0.35, 0.6)
BIN_CENTER = (0.45, -0.38)
BIN_INNER_HALF = 0.1
BIN_WALL = (0.01, 0.07)
"""Bin wall thickness and height (m)."""
BIN_FLOOR = 0.01
"""Bin floor thickness (m): its top is the bin region's surface."""

DEFAULT_CANS: tuple[tuple[str, float, float], ...] = (
    ("can1", 0.5, 0.2),
    ("can2", 0.65, 0.05),
    ("can3", 0.7, 0.3),
)


@dataclass(frozen=True)
class PickPlaceProblem:
    """A scene and the refiners' parameters for it."""

    scene: Scene
    params: PickPlaceParams


def pick_place_scene(
    cans: Sequence[tuple[str, float, float]] = DEFAULT_CANS,
    *,
    delicate: Sequence[str] = (),
    crush_probability: float = 0.2,
    can_radius: float = CAN_RADIUS,
    can_height: float = CAN_HEIGHT,
    obstacles: Sequence[Body] = (),
) -> PickPlaceProblem:
    """A fixed Panda at the near edge of a table, upright cans (cylinders) and a bin on it.

    The robot's base is at the origin facing +x, level with the table top (z = 0); the table spans
    x in [0.25, 0.95], y in [-0.6, 0.6]; the bin's inside is a 0.2 m square centred on
    (0.45, -0.38), walls 7 cm high. ``cans`` gives (name, x, y) of each can standing on the table;
    ``obstacles`` adds fixed bodies. Regions: ``table`` (the table top minus a band along its
    edges) and ``bin`` (the bin's floor); pose symbols ``pose_bin`` and ``bin`` mean the bin,
    any other the table.
    """
    cx, cy = TABLE_CENTER
    hx, hy = TABLE_HALF
    wood, grey = (0.55, 0.4, 0.25, 1.0), (0.35, 0.35, 0.4, 1.0)
    bodies = [
        Body("floor", Box((1.5, 1.5, 0.01)), Pose((0.3, 0.0, -0.71)), color=(0.8, 0.8, 0.8, 1)),
        Body("table", Box((hx, hy, 0.02)), Pose((cx, cy, -0.02)), color=wood),
        # Under the robot, 6 mm below its base link (whose hull dips 4 mm under its frame).
        Body("pedestal", Box((0.12, 0.12, 0.347)), Pose((-0.04, 0.0, -0.353)), color=grey),
    ]
    bx, by = BIN_CENTER
    inner, (wall_t, wall_h) = BIN_INNER_HALF, BIN_WALL
    bin_color = (0.25, 0.45, 0.3, 1.0)
    bodies.append(
        Body("bin_floor", Box((inner + wall_t, inner + wall_t, BIN_FLOOR / 2)),
             Pose((bx, by, BIN_FLOOR / 2)), color=bin_color)
    )
    offset = inner + wall_t / 2
    for name, (dx, dy), half in (
        ("bin_wall_px", (offset, 0.0), (wall_t / 2, inner + wall_t, wall_h / 2)),
        ("bin_wall_nx", (-offset, 0.0), (wall_t / 2, inner + wall_t, wall_h / 2)),
        ("bin_wall_py", (0.0, offset), (inner, wall_t / 2, wall_h / 2)),
        ("bin_wall_ny", (0.0, -offset), (inner, wall_t / 2, wall_h / 2)),
    ):
        pose = Pose((bx + dx, by + dy, BIN_FLOOR + wall_h / 2))
        bodies.append(Body(name, Box(half), pose, color=bin_color))
    bodies.extend(obstacles)
    for i, (name, x, y) in enumerate(cans):
        hue = (0.85, 0.2 + 0.25 * (i % 3), 0.15 + 0.3 * ((i // 3) % 3), 1.0)
        bodies.append(
            Body(name, Cylinder(can_radius, can_height), Pose((x, y, can_height / 2)),
                 movable=True, color=hue)
        )
    scene = Scene(tuple(bodies), panda_robot(Pose((0.0, 0.0, 0.0))), (("name", "pick_place"),))
    margin = 0.05
    regions = (
        Region("table", (cx - hx + margin + 0.05, cy - hy + margin),
               (cx + hx - margin, cy + hy - margin), 0.0),
        Region("bin", (bx - inner, by - inner), (bx + inner, by + inner), BIN_FLOOR),
    )
    params = PickPlaceParams(
        regions=regions,
        delicate=tuple(delicate),
        crush_probability=crush_probability,
        pose_regions=(("bin", "bin"), ("pose_bin", "bin")),
    )
    return PickPlaceProblem(scene, params)


def start_state(scene: Scene) -> ConcreteState:
    """The scene's initial concrete state: robot at home, movable bodies at their scene poses."""
    return ConcreteState.make(
        scene.robot.home_config(), {b.name: b.pose for b in scene.bodies if b.movable}
    )


def bin_goal(can: str, *, can_height: float = CAN_HEIGHT) -> Goal:
    """Goal "``can`` is in the bin and the hand is empty", as atoms and geometric conditions."""
    bx, by = BIN_CENTER
    inner = BIN_INNER_HALF
    low = (bx - inner, by - inner, BIN_FLOOR)
    high = (bx + inner, by + inner, BIN_FLOOR + can_height)
    return Goal(
        atoms=(f"(at {can} pose_bin)", "(handempty)"),
        conditions=(GoalCondition("in_region", object=can, low=low, high=high),
                    GoalCondition("hand_empty")),
    )


@dataclass(frozen=True)
class ExampleProblem:
    """A pick-and-place problem with one RTL path to refine, and what its leaf must satisfy."""

    problem: PickPlaceProblem
    start: ConcreteState
    steps: tuple[PathStep, ...]
    goal: Goal
    root_atoms: tuple[str, ...] = field(default=())


def example_problem(can: str = "can1", *, delicate: bool = True) -> ExampleProblem:
    """Move ``can`` into the bin: ``pick`` (outcome ``ok``) then ``place`` at ``pose_bin``.

    With ``delicate`` the pick also has the ``crushed`` outcome (probability 0.2), so the refined
    path covers probability 0.8.
    """
    problem = pick_place_scene(delicate=(can,) if delicate else ())
    pick = ActionRef("pick", (can, f"grasp_{can}", f"traj_pick_{can}"))
    place = ActionRef("place", (can, "pose_bin", f"traj_place_{can}"))
    steps = tuple(PathStep(a, "ok", outcomes(a, problem.params)) for a in (pick, place))
    return ExampleProblem(problem, start_state(problem.scene), steps, bin_goal(can), ("(handempty)",))
