"""Inverse kinematics for grasp and placement poses: damped least squares with random restarts.

:func:`solve_ik` looks for a configuration whose end-effector frame (the robot spec's ``ee_link``)
is at a target pose, within :data:`POSITION_TOL` (1 mm) and :data:`ORIENTATION_TOL` (0.01 rad),
inside the joint limits, and valid for the given ``is_valid`` (usually a collision checker, which
then also covers the held object). The first attempt starts from the robot's current joints (or
``start``), later ones from uniformly random joints (``seed``-ed). A mobile or flying robot keeps
its base where ``base`` says: choosing a base pose is a generator's job, not IK's.

The solver is our own damped least squares on PyBullet's ``calculateJacobian`` (position and
orientation, clamped to the joint limits). PyBullet's ``calculateInverseKinematics`` was measured
first: with the joint-limit (null-space) arguments it reached 0 of 50 reachable Panda targets
within 1 mm (errors of 1-5 cm), and without them, iterated, 20 of 30. This solver reaches 50 of 50
(about 30 ms each, most on the first attempt).

The result says why it failed (``unreachable``: no attempt got within tolerance; ``in_collision``:
some did, but every such configuration was invalid; ``timeout``), which is what a refiner turns
into failure facts.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pybullet as p

from common.concrete_state import Pose
from workers.world import World, make_config_setter

POSITION_TOL = 1e-3
"""Largest accepted end-effector position error, metres."""
ORIENTATION_TOL = 1e-2
"""Largest accepted end-effector orientation error, radians."""

DAMPING = 1e-2
"""Damping of the least-squares step."""
MAX_STEP = 0.5
"""Largest joint change (rad) of one step."""
CONVERGENCE = 3.0
"""An attempt iterates until its errors are this many times below the tolerances."""
STALL_ITERATIONS = 8
"""Iterations without a 1% better error after which an attempt gives up (a joint limit, or out
of reach): a random restart is a better use of the time."""

IKStatus = Literal["solved", "unreachable", "in_collision", "timeout"]


@dataclass(frozen=True)
class IKResult:
    """Outcome of :func:`solve_ik`. ``config`` is the full configuration vector (base first).

    ``position_error`` / ``orientation_error`` are those of ``config`` when solved, else of the
    closest attempt (``inf`` if none was made).
    """

    status: IKStatus
    config: tuple[float, ...] | None
    position_error: float
    orientation_error: float
    attempts: int

    @property
    def solved(self) -> bool:
        """Whether a valid configuration at the target was found."""
        return self.status == "solved"


def pose_error(a: Pose, b: Pose) -> tuple[float, float]:
    """(position distance in m, rotation angle in rad) between two poses."""
    dp = math.dist(a.position, b.position)
    dot = abs(sum(x * y for x, y in zip(a.orientation, b.orientation)))
    norm = math.sqrt(sum(x * x for x in a.orientation) * sum(x * x for x in b.orientation))
    return dp, 2.0 * math.acos(min(1.0, dot / norm))


def _movable_dofs(world: World) -> list[int]:
    """Joint indices of the robot's movable (non-fixed) joints: PyBullet's IK vector order."""
    body, cid = world.robot.body, world.client
    return [
        j
        for j in range(p.getNumJoints(body, physicsClientId=cid))
        if p.getJointInfo(body, j, physicsClientId=cid)[2] != p.JOINT_FIXED
    ]


def iter_ik(
    world: World,
    target: Pose,
    *,
    is_valid: Callable[[Sequence[float]], bool],
    max_time: float,
    seed: int,
    base: Sequence[float] = (),
    start: Sequence[float] | None = None,
    max_attempts: int = 20,
    iterations: int = 100,
    position_tol: float = POSITION_TOL,
    orientation_tol: float = ORIENTATION_TOL,
    stats: dict | None = None,
) -> Iterator[tuple[float, ...]]:
    """Yield distinct valid IK configurations (full vectors) until attempts or time run out.

    Arguments are those of :func:`solve_ik`. ``stats``, if given, is filled with the attempt
    count, the best errors seen and whether any attempt reached the pose.
    """
    robot = world.robot
    if robot.ee_link is None or not robot.joint_indices:
        raise ValueError("IK needs a robot with joints and an end-effector link")
    deadline = time.perf_counter() + max_time
    n_base = robot.spec.base_dims
    if len(base) != n_base:
        raise ValueError(f"base must have {n_base} coordinates")
    base = tuple(float(v) for v in base)
    limits = np.array(robot.limits[n_base:], dtype=float)
    set_config = make_config_setter(world)
    jacobian = _make_jacobian(world)
    rng = random.Random(seed)
    found: list[tuple[float, ...]] = []
    info = stats if stats is not None else {}
    info.update(attempts=0, reached=False, position_error=math.inf, orientation_error=math.inf)
    if start is not None:
        q0 = list(start[n_base:])
    else:
        q0 = [
            p.getJointState(robot.body, j, physicsClientId=world.client)[0]
            for j in robot.joint_indices
        ]
    for attempt in range(max_attempts):
        if time.perf_counter() >= deadline:
            info["timeout"] = True
            return
        info["attempts"] = attempt + 1
        if attempt > 0:
            q0 = [rng.uniform(lo, hi) for lo, hi in limits]
        joints, dp, da = _dls(
            base,
            np.array(q0, dtype=float),
            target,
            limits,
            set_config,
            jacobian,
            iterations,
            position_tol / CONVERGENCE,
            orientation_tol / CONVERGENCE,
        )
        if dp + da < info["position_error"] + info["orientation_error"]:
            info.update(position_error=dp, orientation_error=da)
        if dp > position_tol or da > orientation_tol:
            continue
        info["reached"] = True
        q = base + joints
        if any(max(abs(a - b) for a, b in zip(q, f)) < 1e-3 for f in found):
            continue  # the same solution again
        if not is_valid(q):
            continue
        found.append(q)
        info.update(position_error=dp, orientation_error=da)
        yield q


def _rotation_error(target: Sequence[float], current: Sequence[float]) -> tuple[float, ...]:
    """Axis-angle vector (world frame) of the rotation taking ``current`` to ``target``."""
    x1, y1, z1, w1 = target
    x2, y2, z2, w2 = -current[0], -current[1], -current[2], current[3]  # conjugate
    w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    vx = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    vy = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    vz = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    if w < 0:
        w, vx, vy, vz = -w, -vx, -vy, -vz
    s = math.sqrt(vx * vx + vy * vy + vz * vz)
    scale = 2.0 if s < 1e-12 else 2.0 * math.atan2(s, w) / s
    return vx * scale, vy * scale, vz * scale


def _make_jacobian(world: World):
    """``jacobian(q) -> (pos, orn, J)``: the end-effector pose and its 6 x n Jacobian over the
    joints, at joint values ``q`` (the robot must already be set to them, base included). The
    base stays where it is between calls: its turn is read once."""
    robot = world.robot
    cid, body, ee = world.client, robot.body, robot.ee_link
    dofs = _movable_dofs(world)
    columns = [dofs.index(j) for j in robot.joint_indices]
    n = len(dofs)
    zeros = [0.0] * n
    # The other movable joints (fingers) keep their values during IK: read them once.
    q_all = [s[0] for s in p.getJointStates(body, dofs, physicsClientId=cid)]
    # calculateJacobian wants the point in the link's inertial frame: the link origin is there.
    info = p.getLinkState(body, ee, computeForwardKinematics=True, physicsClientId=cid)
    inv_pos, _ = p.invertTransform(info[2], info[3])
    local = list(inv_pos)
    turn: list[np.ndarray | None] = []  # both read at the first call
    cols: list[int] = []
    link_state, calculate, asarray = p.getLinkState, p.calculateJacobian, np.asarray

    def jacobian(q: Sequence[float]):
        state = link_state(body, ee, computeForwardKinematics=True, physicsClientId=cid)
        for c, v in zip(columns, q):
            q_all[c] = v
        lin, ang = calculate(body, ee, local, q_all, zeros, zeros, physicsClientId=cid)
        if not turn:
            turn.append(_world_turn(body, cid))
            offset = len(lin[0]) - n  # a floating base adds 6 leading columns
            cols.extend(offset + c for c in columns)
        jac = asarray(lin + ang)[:, cols]
        return state[4], state[5], jac if turn[0] is None else turn[0] @ jac

    return jacobian


def _world_turn(body: int, cid: int) -> np.ndarray | None:
    """The 6 x 6 rotation taking a Jacobian from the base's frame (calculateJacobian's) to the
    world's, or ``None`` when the base is not turned (a mobile base turned by yaw otherwise
    steps every iteration the wrong way)."""
    orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)[1]
    if max(abs(v - w) for v, w in zip(orn, (0.0, 0.0, 0.0, 1.0))) < 1e-12:
        return None
    turn = np.zeros((6, 6))
    turn[:3, :3] = turn[3:, 3:] = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
    return turn


_EYE6 = np.eye(6)


def _dls(base, q, target: Pose, limits, set_config, jacobian, iterations, pos_eps, rot_eps):
    """Damped least squares from ``q``, clamped to ``limits``; returns (joints, dp, da)."""
    damping = DAMPING * _EYE6
    tx, ty, tz = target.position
    torn = target.orientation
    lo, hi = limits[:, 0], limits[:, 1]
    dp = da = math.inf
    best, since_best = math.inf, 0
    err = np.empty(6)
    sqrt = math.sqrt
    for _ in range(iterations):
        joints = q.tolist()
        set_config(base + tuple(joints))
        (px, py, pz), orn, jac = jacobian(joints)
        ex, ey, ez = tx - px, ty - py, tz - pz
        rx, ry, rz = _rotation_error(torn, orn)
        dp, da = sqrt(ex * ex + ey * ey + ez * ez), sqrt(rx * rx + ry * ry + rz * rz)
        if dp < pos_eps and da < rot_eps:
            break
        score = dp + 0.1 * da
        if score < 0.99 * best:
            best, since_best = score, 0
        else:
            since_best += 1
            if since_best >= STALL_ITERATIONS:
                break
        err[:] = (ex, ey, ez, rx, ry, rz)
        step = jac.T @ np.linalg.solve(jac @ jac.T + damping, err)
        norm = float(abs(step).max())
        if norm > MAX_STEP:
            step *= MAX_STEP / norm
        q = np.minimum(np.maximum(q + step, lo), hi)
    else:
        joints = q.tolist()
        set_config(base + tuple(joints))
        pos, orn, _ = jacobian(joints)
        dp = math.dist(pos, target.position)
        da = math.hypot(*_rotation_error(target.orientation, orn))
    return tuple(q.tolist()), dp, da


def solve_ik(
    world: World,
    target: Pose,
    *,
    is_valid: Callable[[Sequence[float]], bool],
    max_time: float,
    seed: int,
    base: Sequence[float] = (),
    start: Sequence[float] | None = None,
    max_attempts: int = 20,
    iterations: int = 100,
    position_tol: float = POSITION_TOL,
    orientation_tol: float = ORIENTATION_TOL,
) -> IKResult:
    """First valid configuration putting the end effector at ``target`` (see module docstring).

    ``base`` gives the base coordinates of a mobile/flying robot (empty for a fixed one);
    ``start`` a full configuration vector to try first (default: the robot's current joints);
    ``max_attempts`` bounds the restarts and ``iterations`` PyBullet's iterations per attempt.
    The robot is left at the last configuration tried.
    """
    stats: dict = {}
    solutions = iter_ik(
        world,
        target,
        is_valid=is_valid,
        max_time=max_time,
        seed=seed,
        base=base,
        start=start,
        max_attempts=max_attempts,
        iterations=iterations,
        position_tol=position_tol,
        orientation_tol=orientation_tol,
        stats=stats,
    )
    q = next(solutions, None)
    if q is not None:
        return IKResult(
            "solved", q, stats["position_error"], stats["orientation_error"], stats["attempts"]
        )
    if stats.get("timeout"):
        status: IKStatus = "timeout"
    else:
        status = "in_collision" if stats["reached"] else "unreachable"
    return IKResult(
        status, None, stats["position_error"], stats["orientation_error"], stats["attempts"]
    )
