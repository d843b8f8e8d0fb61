"""Driving a mobile arm's base from one pose to another with the arm tucked.

:func:`drive` is the motion a domain's ``drive``/``move_base`` refiner builds on. It returns the
whole trajectory as configuration vectors ``(x, y, yaw, q1, ..., qn)`` (one segment: what the
gripper holds does not change), or why there is none:

1. **tuck** — a straight joint-space motion of the arm from its current joints to ``tuck``, the
   base still (skipped when the arm is there already);
2. **drive** — an OMPL plan in the base's own space (x and y bounded by the robot's
   ``base_limits``, yaw an SO(2) coordinate that wraps at ``±pi``: every straight base motion
   turns the shorter way, :mod:`common.straight_motion`), every state checked with the arm at the
   tuck and the held object, if any, carried in the gripper. The yaws of the plan's intermediate
   waypoints (random tree vertices) are then spread evenly along the way, from the start's yaw
   to the goal's the shorter way round, where that stays collision-free: the base turns once,
   steadily, instead of at every vertex.

Every motion is checked at the toolkit's fine resolution (the validator's:
:data:`workers.manip.arm.FINE_RESOLUTION`), with the yaw wrapping, so the trajectory passes
``stamp validate``. Each plan takes at most ``ctx.motion_budget()`` seconds; the yaw spreading
stops at ``ctx.deadline`` (the final re-check at the fine resolution always runs).

Unlike :meth:`Arm.straight <workers.manip.arm.Arm.straight>` and
:meth:`Arm.path_is_valid <workers.manip.arm.Arm.path_is_valid>`, which interpolate every
coordinate linearly, the checks here pass the robot's wrapped coordinates
(:attr:`common.scene.RobotSpec.wrapped`): a base motion across ``±pi`` is checked the way the
validator replays it.
"""

from __future__ import annotations

import itertools
import math
import random
from collections.abc import Callable, Sequence

from common.concrete_state import ConcreteState
from common.scene import PANDA_TUCK
from common.straight_motion import angle_delta, deltas, lerp, wrap_angle
from workers.collision import CollisionChecker
from workers.manip.arm import Arm, Path
from workers.motion import interpolate, motion_is_valid, path_is_valid, plan_motion
from workers.refiner import RefineContext

__all__ = ["PLAN_ATTEMPTS", "drive"]

PLAN_ATTEMPTS = 3
"""Base plans tried (each with its own seed, within the deadline) before a drive gives up on a
plan whose re-check at the fine resolution fails."""

EVEN_TURN_STEP = 0.1
"""Metres between the cuts of a path whose yaws cannot all be spread at once (see
:func:`_even_turn`)."""
EVEN_TURN_SHARES = (1.0, 0.75, 0.5, 0.25)
"""How much of the way to its even yaw a cut is turned, tried in order (see
:func:`_even_turn`)."""

Base = tuple[float, float, float]


def drive(arm: Arm, state: ConcreteState, base_goal: Sequence[float], rng: random.Random,
          ctx: RefineContext, tuck: Sequence[float] = PANDA_TUCK) -> Path | str:
    """The trajectory that tucks the arm of ``state``'s mobile robot and drives its base to
    ``base_goal`` ``(x, y, yaw)`` (the yaw taken modulo ``2 pi``), or why there is none (see
    the module docstring). The first waypoint is ``state``'s configuration; every later one has
    the arm at ``tuck``, and the last is ``base_goal`` with the arm at ``tuck``.
    ``ValueError`` for a robot that is not mobile or a ``tuck`` of the wrong length."""
    spec = arm.world.robot.spec
    if spec.kind != "mobile":
        raise ValueError(f"drive needs a mobile robot, not a {spec.kind} one")
    tuck = tuple(float(v) for v in tuck)
    if len(tuck) != len(spec.active_joints):
        raise ValueError(f"the tuck has {len(tuck)} joints, the arm {len(spec.active_joints)}")
    if len(base_goal) != 3:
        raise ValueError(f"a base goal is (x, y, yaw), not {tuple(base_goal)}")
    limits = arm.limits[:3]
    goal: Base = (float(base_goal[0]), float(base_goal[1]), wrap_angle(float(base_goal[2])))
    outside = _outside(goal, limits)
    if outside:
        return f"the base goal {_show(goal)} is outside the base limits ({outside})"
    wrapped = spec.wrapped
    q0 = arm.vector(state)
    start: Base = (q0[0], q0[1], q0[2])
    outside = _outside(start, limits)
    if outside:
        return f"the start base {_show(start)} is outside the base limits ({outside})"
    checker = arm.checker(state)
    if not checker.is_valid(q0):
        return f"the start configuration is in collision{_with(checker, q0)}"
    q_tuck = start + tuck
    path = [tuple(q0)]
    if max(abs(a - b) for a, b in zip(q0, q_tuck)) > 0.0:
        if not motion_is_valid(q0, q_tuck, checker.is_valid, arm.fine, wrapped):
            hit = next((q for q in interpolate((q0, q_tuck), arm.fine, wrapped) if checker(q)),
                       q_tuck)
            return f"tucking the arm collides{_with(checker, hit)}"
        path.append(q_tuck)
    q_goal = goal + tuck
    if not checker.is_valid(q_goal):
        return f"the base goal {_show(goal)} is in collision{_with(checker, q_goal)}"

    def base_valid(b: Sequence[float]) -> bool:
        return checker.is_valid((b[0], b[1], b[2]) + tuck)

    fine = arm.fine[:3]
    resolution = arm.resolution[:3]
    why = "out of time"
    for _ in range(PLAN_ATTEMPTS):
        budget = ctx.motion_budget()
        if budget <= 0.0:
            break
        plan = plan_motion(start, goal, base_valid, limits, max_time=budget,
                           seed=rng.randrange(2**31), resolution=resolution, wrapped=(2,))
        if not plan.solved:
            return f"no base path to {_show(goal)} within {budget:.3g} s ({plan.status})"
        base_path = _even_turn([tuple(b) for b in plan.path], base_valid, fine, ctx.expired)
        full = [b + tuck for b in base_path]
        if path_is_valid(full, checker.is_valid, arm.fine, wrapped):
            return tuple(path + full[1:])
        why = "no base path valid at the fine resolution"
    return f"{why} to {_show(goal)}"


def _even_turn(path: list[Base], valid, fine: Sequence[float],
               expired: Callable[[], bool]) -> list[Base]:
    """``path`` with its yaws spread evenly along it: the shorter turn from its first yaw to its
    last shared out by the distance driven. All at once if that whole path is valid at
    ``fine``; else waypoint by waypoint (:func:`_toward_even`), then again at cuts at most
    :data:`EVEN_TURN_STEP` apart along the motions that gives, and the cuts that end up on the
    straight motion between their neighbours are dropped again (the motion is the same). Once
    ``expired()``, the waypoints left keep their yaws."""
    if len(path) < 3:
        return path
    even = _spread(path)
    if even is None or path_is_valid(even, valid, fine, (2,)):
        return path if even is None else even
    out = _toward_even(path, valid, fine, expired)
    out = _toward_even(_cut(out, EVEN_TURN_STEP), valid, fine, expired)
    kept = [out[0]]
    for i in range(1, len(out) - 1):
        if not _on_motion(kept[-1], out[i], out[i + 1]):
            kept.append(out[i])
    return kept + [out[-1]]


def _toward_even(path: list[Base], valid, fine: Sequence[float],
                 expired: Callable[[], bool]) -> list[Base]:
    """``path`` with each intermediate waypoint in turn (the first to the last) turned as far
    toward its yaw in :func:`_spread` (the shares of :data:`EVEN_TURN_SHARES`) as keeps both of
    its motions valid at ``fine``, until ``expired()``."""
    target = _spread(path)
    if target is None:
        return path
    out = list(path)
    for i in range(1, len(out) - 1):
        if expired():
            break
        x, y, yaw = out[i]
        gap = angle_delta(yaw, target[i][2])
        for share in EVEN_TURN_SHARES:
            q = (x, y, wrap_angle(yaw + share * gap))
            if (valid(q) and motion_is_valid(out[i - 1], q, valid, fine, (2,))
                    and motion_is_valid(q, out[i + 1], valid, fine, (2,))):
                out[i] = q
                break
    return out


def _spread(path: Sequence[Base]) -> list[Base] | None:
    """``path`` with each intermediate yaw where an even turn from the first yaw to the last
    has it by that waypoint's distance along (``None``: a path that does not move in x, y)."""
    along = [0.0]
    for a, b in itertools.pairwise(path):
        along.append(along[-1] + math.hypot(b[0] - a[0], b[1] - a[1]))
    if along[-1] <= 0.0:
        return None
    yaw0 = path[0][2]
    turn = angle_delta(yaw0, path[-1][2])
    return [path[0]] + [(x, y, wrap_angle(yaw0 + turn * s / along[-1]))
                        for (x, y, _), s in zip(path[1:-1], along[1:-1])] + [path[-1]]


def _cut(path: Sequence[Base], step: float) -> list[Base]:
    """The same motions with waypoints at most ``step`` apart in x, y added along them."""
    out = [path[0]]
    for a, b in itertools.pairwise(path):
        n = max(1, math.ceil(math.hypot(b[0] - a[0], b[1] - a[1]) / step))
        d = deltas(a, b, (2,))
        out += [tuple(lerp(a, d, k / n, (2,))) for k in range(1, n)] + [b]
    return out


def _on_motion(a: Base, q: Base, b: Base, tol: float = 1e-9) -> bool:
    """Whether ``q`` is a state strictly inside the straight motion ``a -> b``."""
    d = deltas(a, b, (2,))
    k = max(range(3), key=lambda i: abs(d[i]))
    if abs(d[k]) <= tol:
        return False
    t = deltas(a, q, (2,))[k] / d[k]
    if not 0.0 < t < 1.0:
        return False
    on = lerp(a, d, t, (2,))
    return max(abs(on[0] - q[0]), abs(on[1] - q[1]), abs(angle_delta(on[2], q[2]))) <= tol


def _outside(base: Sequence[float], limits: Sequence[tuple[float, float]]) -> str:
    """Which of ``base``'s x and y is outside ``limits`` (and by which bounds), or ``""``; the
    yaw wraps, so it is never outside."""
    for name, v, (lo, hi) in zip("xy", base, limits):
        if not lo - 1e-9 <= v <= hi + 1e-9:
            return f"{name} in [{lo:g}, {hi:g}]"
    return ""


def _show(base: Sequence[float]) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in base) + ")"


def _with(checker: CollisionChecker, q: Sequence[float]) -> str:
    """`` with BODY, ...`` naming the bodies the robot (or what it holds) hits at ``q``."""
    names = sorted(checker.colliding_bodies(q))
    return f" with {', '.join(names)}" if names else " (the robot with itself or what it holds)"
