"""One problem's arm in its world: the checks, IK and motions every manipulation refiner uses.

An :class:`Arm` is built once per world (:meth:`Arm.of`). It plans at the planner's default
resolution and re-checks every final motion at :data:`FINE_RESOLUTION`, the resolution
``stamp validate`` replays at, so a trajectory a refiner returns passes the validator (a
straight or via-point motion is checked at the fine resolution at once, not twice).

- :meth:`Arm.checker`: load a concrete state and get a collision checker with its attachment;
- :meth:`Arm.ik`: IK for an end-effector pose within :data:`IK_TIME` and the job's deadline,
  the base kept where the start configuration has it;
- :meth:`Arm.plan`: an OMPL motion valid at the fine resolution, or ``None``; a mobile arm's
  base stays where it is (the arm moves alone; driving is :mod:`workers.manip.drive`'s);
- :meth:`Arm.straight`: whether the joint-space straight line between two configurations is;
- :meth:`Arm.cartesian`: waypoints moving the end effector straight along a world direction
  (orientation kept), each an IK solution seeded from the previous one;
- :meth:`Arm.blockers`: the free movable bodies in the way of a motion, found by planning with
  them ignored: what becomes ``(obstructs ...)`` failure facts.
"""

from __future__ import annotations

import itertools
import math
import random
from collections.abc import Sequence
from dataclasses import dataclass

from common.concrete_state import ConcreteState, Pose, RobotConfig
from workers.collision import CollisionChecker
from workers.ik import IKResult, solve_ik
from workers.manip.poses import shifted
from workers.motion import default_resolution, interpolate, motion_is_valid, plan_motion
from workers.refiner import RefineContext
from workers.world import World, ee_pose, set_config, set_state

FINE_RESOLUTION = 0.01
"""Radians per joint step (metres per base-translation step: half of it) at which final
trajectories are checked: the validator's resolution."""
IK_TIME = 0.3
"""Seconds for one IK call (capped by the deadline)."""
IK_ATTEMPTS = 8
"""Random restarts of one IK call."""
CARTESIAN_STEP = 0.02
"""End-effector step (m) between two IK waypoints of a straight Cartesian motion."""
CARTESIAN_POSITION_TOL = 2e-4
"""IK position tolerance (m) at a Cartesian waypoint: a held body follows the gripper exactly."""
CARTESIAN_ORIENTATION_TOL = 2e-3
"""IK orientation tolerance (rad) at a Cartesian waypoint."""
MAX_CARTESIAN_JUMP = 0.3
"""Largest joint change (rad) between two Cartesian waypoints by default: more means the IK
jumped branches and the end effector would leave the straight line in between."""

Path = tuple[tuple[float, ...], ...]

CHECKED_FINE = frozenset({"direct", "via"})
"""The planners of :func:`workers.motion.plan_motion` whose paths :meth:`Arm.plan` has checked
at the fine resolution already (its ``cheap_resolution``): no second pass."""


@dataclass(frozen=True)
class _Planned:
    """A path of :meth:`Arm._plan` and the planner that found it."""

    path: Path
    planner: str


@dataclass(frozen=True, eq=False)
class Arm:
    """A world and the resolutions its motions are planned (``resolution``) and checked
    (``fine``) at."""

    world: World
    resolution: tuple[float, ...]
    fine: tuple[float, ...]

    @classmethod
    def of(cls, world: World) -> Arm:
        """The arm of ``world``: the planner's default resolution, re-checked at the fine one."""
        robot = world.robot.spec
        resolution = default_resolution(robot.base_dims, len(robot.active_joints))
        fine = tuple(r * FINE_RESOLUTION / max(resolution) for r in resolution)
        return cls(world, resolution, fine)

    @property
    def limits(self) -> tuple[tuple[float, float], ...]:
        """Bounds of the whole configuration vector (base first, then the joints)."""
        return self.world.robot.limits

    def vector(self, state: ConcreteState) -> tuple[float, ...]:
        """The configuration vector of ``state``'s robot."""
        return self.world.scene.robot.vector_from_config(state.robot)

    def config(self, q: Sequence[float]) -> RobotConfig:
        """The :class:`RobotConfig` of configuration vector ``q``."""
        return self.world.scene.robot.config_from_vector(tuple(q))

    def base(self, q: Sequence[float]) -> tuple[float, ...]:
        """The base coordinates at the front of ``q`` (none for a bolted arm)."""
        return tuple(q[: self.world.robot.spec.base_dims])

    def checker(self, state: ConcreteState, ignore: Sequence[str] = ()) -> CollisionChecker:
        """Load ``state`` into the world and return a checker with its attachment (the held
        object and what rides on it) in force, blind to the bodies in ``ignore``."""
        set_state(self.world, state)
        return CollisionChecker(self.world, state.held, ignore=ignore, carried=state.carried())

    def ee_at(self, q: Sequence[float]) -> Pose:
        """The end effector's world pose at configuration ``q`` (which it leaves set)."""
        set_config(self.world, q)
        return ee_pose(self.world)

    def ik(self, target: Pose, checker: CollisionChecker, rng: random.Random,
           ctx: RefineContext, start: Sequence[float], attempts: int = IK_ATTEMPTS,
           **tolerances: float) -> IKResult:
        """IK for ``target`` from ``start`` (base kept), within :data:`IK_TIME` and the
        deadline; ``tolerances`` are :func:`workers.ik.solve_ik`'s ``position_tol`` and
        ``orientation_tol``."""
        return solve_ik(self.world, target, is_valid=checker.is_valid,
                        max_time=min(IK_TIME, ctx.remaining()), seed=rng.randrange(2**31),
                        base=self.base(start), start=start, max_attempts=attempts,
                        **tolerances)

    def straight(self, a: Sequence[float], b: Sequence[float],
                 checker: CollisionChecker) -> bool:
        """Whether the joint-space straight motion ``a -> b`` is valid at the fine resolution."""
        return motion_is_valid(a, b, checker.is_valid, self.fine, certify=checker.certify)

    def path_is_valid(self, path: Sequence[Sequence[float]], checker: CollisionChecker) -> bool:
        """Whether a whole piecewise-straight path is valid at the fine resolution."""
        return checker.is_valid(path[0]) and all(
            self.straight(a, b, checker) for a, b in itertools.pairwise(path))

    def plan(self, q_from: Sequence[float], q_to: Sequence[float], checker: CollisionChecker,
             rng: random.Random, ctx: RefineContext) -> Path | None:
        """A planned path ``q_from -> q_to`` valid at the fine resolution, or ``None``. The base
        coordinates of a mobile arm stay at ``q_from``'s (``q_to`` must share them)."""
        budget = ctx.motion_budget()
        if budget <= 0:
            return None
        plan = self._plan(q_from, q_to, checker.is_valid, budget, rng.randrange(2**31),
                          fine_first=True, certify=checker.certify)
        if plan is None or (plan.planner not in CHECKED_FINE and
                            not self.path_is_valid(plan.path, checker)):
            return None
        return plan.path

    def _plan(self, q_from: Sequence[float], q_to: Sequence[float], is_valid, budget: float,
              seed: int, fine_first: bool = False, certify=None) -> _Planned | None:
        """A motion in the arm's joints alone, the base (if any) held at ``q_from``'s: straight
        or through one via point (checked at the fine resolution with ``fine_first``), else
        OMPL's; ``certify`` is the checker's (:mod:`workers.free_space`)."""
        n = self.world.robot.spec.base_dims
        base = tuple(q_from[:n])
        if tuple(q_to[:n]) != base:
            raise ValueError("an arm motion keeps the base where it is")
        valid = is_valid if not n else (lambda q: is_valid(base + tuple(q)))
        if n and certify is not None:
            whole = certify

            def certify(a, b, steps_n, steps):  # the base coordinates put back in front
                return whole(base + tuple(a), base + tuple(b), steps_n, steps)

        plan = plan_motion(q_from[n:], q_to[n:], valid, self.limits[n:], max_time=budget,
                           seed=seed, resolution=self.resolution[n:],
                           cheap_resolution=self.fine[n:] if fine_first else None,
                           certify=certify)
        if not plan.solved:
            return None
        return _Planned(tuple(base + tuple(q) for q in plan.path), plan.planner)

    def cartesian(self, checker: CollisionChecker, q_start: Sequence[float],
                  direction: Sequence[float], distance: float, rng: random.Random,
                  ctx: RefineContext, max_jump: float = MAX_CARTESIAN_JUMP) -> Path | str:
        """Waypoints moving the end effector straight by ``distance`` along ``direction``
        (world frame, orientation kept) from ``q_start``, each valid for ``checker``, at most
        ``max_jump`` (rad, every joint) from the previous one and joined to it by a motion
        valid at the fine resolution; or why there are none."""
        start = self.ee_at(q_start)
        steps = max(1, math.ceil(distance / CARTESIAN_STEP - 1e-9))
        path = [tuple(q_start)]
        for k in range(1, steps + 1):
            if ctx.expired():
                return "out of time"
            target = shifted(start, direction, distance * k / steps)
            ik = self.ik(target, checker, rng, ctx, path[-1], attempts=1,
                         position_tol=CARTESIAN_POSITION_TOL,
                         orientation_tol=CARTESIAN_ORIENTATION_TOL)
            if not ik.solved:
                return f"waypoint {k}/{steps} {ik.status}"
            q = ik.config
            if max(abs(a - b) for a, b in zip(q, path[-1])) > max_jump:
                return f"waypoint {k}/{steps} jumps"
            if not self.straight(path[-1], q, checker):
                return f"waypoint {k}/{steps} reached through a collision"
            path.append(q)
        return tuple(path)

    def blockers(self, state: ConcreteState, q_from: Sequence[float],
                 goal: Pose | Sequence[float], rng: random.Random, ctx: RefineContext,
                 exclude: Sequence[str] = ()) -> tuple[str, ...]:
        """Free movable bodies in the way of the motion from ``q_from`` to ``goal`` (a
        configuration, or an end-effector pose reached by IK), found by planning with every
        free movable ignored; ``exclude`` are never named."""
        movables = [name for name, _ in state.objects]
        relaxed = self.checker(state, ignore=movables)
        if isinstance(goal, Pose):
            ik = self.ik(goal, relaxed, rng, ctx, q_from)
            if not ik.solved:
                return ()
            q_goal = ik.config
        else:
            q_goal = tuple(goal)
        plan = self._plan(q_from, q_goal, relaxed.is_valid, max(ctx.motion_budget(), 1e-3),
                          rng.randrange(2**31))
        if plan is None:
            return ()
        strict = CollisionChecker(self.world, state.held, carried=state.carried())
        hit: dict[str, None] = {}
        for q in interpolate(plan.path, self.resolution):
            for name in sorted(strict.colliding_bodies(q)):
                hit[name] = None
        return tuple(n for n in hit if n in movables and n not in exclude)
