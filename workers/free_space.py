"""A cheap proof that many states of a motion are collision-free, so PyBullet need not check them.

A :class:`FreeSpaceCertificate` belongs to one :class:`workers.collision.CollisionChecker` (its
world, held and carried objects and ignored bodies). It proves a state free of every collision
that checker would report: the robot's links, the held and carried objects covered by spheres
(:mod:`workers.sphere_cover`, :mod:`workers.robot_spheres`) moved by batched forward kinematics
(:mod:`workers.batch_fk`), clear of the obstacles' axis-aligned boxes as PyBullet reports them
at the call and of each other, for the pairs the world's collision filters check; pairs too
close for spheres are judged in joint space (:mod:`workers.self_pair_tables`). A state it
cannot prove free is left to PyBullet, so answers never change, only who gives them.

:func:`certificate` returns ``None`` for a robot that is not an arm on a kinematic chain (a
flying box: one check is one body), for a held body with links, and for shapes it cannot cover.
"""

from __future__ import annotations

import os
import weakref
from collections import OrderedDict
from collections.abc import Iterable, Sequence

import numpy as np
import pybullet as p

from common.concrete_state import HeldObject, Pose
from workers.robot_spheres import (
    PLATFORM,
    Part,
    RobotSpheres,
    ball_around,
    robot_spheres,
    sphere_pairs,
    supported,
)
from workers.sphere_cover import Spheres, body_cover, transform
from workers.world import World


class FreeSpaceCertificate:
    """Proofs that states are collision-free for one checker (see the module docstring)."""

    def __init__(self, world: World, robot: RobotSpheres, held: HeldObject | None,
                 carried: Sequence[tuple[str, Pose]], ignore: Iterable[int],
                 riders: Sequence[Spheres]) -> None:
        self.robot = robot
        self._client = world.client
        moving = {world.bodies[held.name]} if held is not None else set()
        moving |= {world.bodies[name] for name, _ in carried}
        skip = moving | set(ignore)
        fixed = {world.bodies[b.name] for b in world.scene.bodies if not b.movable}
        self._obstacles = [(bid, bid in fixed) for bid in world.bodies.values()
                           if bid not in skip]
        self._links = [range(-1, p.getNumJoints(bid, physicsClientId=world.client))
                       for bid, _ in self._obstacles]
        self._grasps = ([transform(held.grasp.position, held.grasp.orientation)]
                        + [transform(rel.position, rel.orientation) for _, rel in carried]
                        if held is not None else [])
        ee = world.robot.ee_link
        self._ee = (ee if ee is not None else -1) + 1
        # spheres: the robot's, then each rider's; balls (parts) likewise
        parts: dict[object, Part] = dict(robot.parts)
        ball_radii = list(robot.ball_radii)
        self._riders = []
        start = robot.spheres
        for k, rider in enumerate(riders):
            center, radius = ball_around(rider)
            parts[("rider", k)] = Part(np.arange(start, start + len(rider)), len(ball_radii))
            ball_radii.append(radius)
            self._riders.append(np.hstack([np.vstack([rider.centers, center]),
                                           np.ones((len(rider) + 1, 1))]))
            start += len(rider)
        self._radii = np.concatenate([robot.radii, *(r.radii for r in riders)])
        self._ball_radii = np.asarray(ball_radii)
        self._part_spheres = [part.spheres for part in parts.values()]
        # a bolted root never meets a fixed body (static against static: PyBullet skips it)
        self._ball_meets_fixed = np.array(
            [not (key == -1 and robot.root is not None) for key in parts])
        # parts that only the base moves (a root link, a platform)
        self._base_only = np.array([not isinstance(key, tuple)
                                    and not robot.fk.depends.get(key, frozenset())
                                    for key in parts])
        self._base = robot.base_dims
        self._pairs = list(robot.pairs)
        gripper = set(world.robot.gripper_links)
        for k in range(len(riders)):
            for link in robot.parts:
                if not (k == 0 and link in gripper):
                    self._pairs.append(sphere_pairs(parts[("rider", k)], parts[link]))
        self._pair_balls = (np.array([a for a, *_ in self._pairs], int),
                            np.array([b for _, b, *_ in self._pairs], int))
        # what a platform box meets: every link but the root, and the riders
        meets = [part for key, part in parts.items() if key not in (-1, PLATFORM)]
        self._on_platform = (np.concatenate([part.spheres for part in meets]) if meets
                             else np.zeros(0, int))

    # -- the public checks ----------------------------------------------------------------------

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """Which rows of ``q`` (``(N, dim)`` configuration vectors) are surely free."""
        q = np.asarray(q, dtype=float)
        return self._tables(q, self._free(q))

    def motion(self, a: Sequence[float], b: Sequence[float], n: int,
               steps: Sequence[int]) -> np.ndarray:
        """Which of the states ``a + (k / n) (b - a)``, ``k`` in ``steps``, are surely free: the
        ``certify`` of :mod:`workers.motion_edges`, whose contract has ``a`` valid. So when the
        base does not move, the parts only the base moves (a platform resting on the floor, a
        root link) are where they are at ``a``, clear of every obstacle, and are not tested
        against them."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        fractions = np.asarray(steps, dtype=float) / n
        q = a + fractions[:, None] * (b - a)
        still = not (a[:self._base] != b[:self._base]).any()
        return self._tables(q, self._free(q, skip=self._base_only if still else None))

    # -- the geometry ---------------------------------------------------------------------------

    def _tables(self, q: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """``ok`` and'ed with what the tables say (they index the joints, not the base)."""
        joints = q[:, self._base:]
        for table in self.robot.tables:
            rows = np.flatnonzero(ok)
            if not len(rows):
                break
            ok[rows] = table.free(joints[rows])
        return ok

    def _free(self, q: np.ndarray, skip: np.ndarray | None = None) -> np.ndarray:
        """Rows of ``q`` whose spheres are clear of the obstacles (but the parts in ``skip``, a
        mask over the parts) and of each other (the tables are not asked)."""
        frames = self.robot.frames(q)
        both = self.robot.centers(frames)
        count = self.robot.spheres
        spheres, balls = [both[:, :count]], [both[:, count:]]
        if self._riders:
            held = frames[:, self._ee] @ self._grasps[0]
            for k, (rider, rel) in enumerate(zip(self._riders, self._grasps)):
                frame = held if k == 0 else held @ rel
                moved = np.einsum("nij,sj->nsi", frame[:, :3, :], rider, optimize=True)
                spheres.append(moved[:, :-1])
                balls.append(moved[:, -1:])
        centers = np.concatenate(spheres, axis=1) if len(spheres) > 1 else spheres[0]
        ball_centers = np.concatenate(balls, axis=1) if len(balls) > 1 else balls[0]
        radii, ball_radii = self._radii, self._ball_radii
        ok = self._clear_of_obstacles(centers, ball_centers, radii, ball_radii, skip)
        rows = np.flatnonzero(ok)
        if len(rows) and self._pairs:
            ok[rows] = self._clear_of_each_other(centers[rows], ball_centers[rows], radii,
                                                 ball_radii)
        box = self.robot.platform_box
        rows = np.flatnonzero(ok)
        if len(rows) and box is not None:
            half, local = box
            frame = frames[rows, -1] @ local
            ok[rows] = _clear_of_box(centers[rows][:, self._on_platform], frame, half,
                                     radii[self._on_platform])
        return ok

    def _boxes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The obstacles' boxes now: centres, half sizes, and whether each is fixed."""
        cid, aabb = self._client, p.getAABB
        lo, hi, fixed = [], [], []
        for (bid, is_fixed), links in zip(self._obstacles, self._links):
            for link in links:
                low, high = aabb(bid, link, cid)
                lo.append(low)
                hi.append(high)
                fixed.append(is_fixed)
        lo, hi = np.asarray(lo).reshape(-1, 3), np.asarray(hi).reshape(-1, 3)
        return (lo + hi) / 2.0, (hi - lo) / 2.0, np.asarray(fixed, bool)

    def _clear_of_obstacles(self, centers: np.ndarray, ball_centers: np.ndarray,
                            radii: np.ndarray, ball_radii: np.ndarray,
                            skip: np.ndarray | None) -> np.ndarray:
        ok = np.ones(len(centers), bool)
        mid, half, fixed = self._boxes()
        if not len(mid):
            return ok
        lo = ball_centers.min(axis=0) - ball_radii[:, None]
        hi = ball_centers.max(axis=0) + ball_radii[:, None]
        near = ((lo[:, None] <= mid + half) & (hi[:, None] >= mid - half)).all(axis=-1)
        near &= self._ball_meets_fixed[:, None] | ~fixed[None, :]
        if skip is not None:
            near &= ~skip[:, None]
        balls, boxes = np.nonzero(near)
        if not len(balls):
            return ok
        touch = ~_clear(ball_centers[:, balls], mid[boxes], half[boxes], ball_radii[balls])
        rows = np.flatnonzero(touch.any(axis=1))
        if not len(rows):
            return ok
        close = touch[rows].any(axis=0)
        index = [self._part_spheres[ball] for ball in balls[close].tolist()]
        spheres = np.concatenate(index)
        sphere_boxes = np.repeat(boxes[close], [len(i) for i in index])
        ok[rows] = _clear(centers[rows][:, spheres], mid[sphere_boxes], half[sphere_boxes],
                          radii[spheres]).all(axis=1)
        return ok

    def _clear_of_each_other(self, centers: np.ndarray, ball_centers: np.ndarray,
                             radii: np.ndarray, ball_radii: np.ndarray) -> np.ndarray:
        a, b = self._pair_balls
        gap = ball_centers[:, a] - ball_centers[:, b]
        reach = ball_radii[a] + ball_radii[b]
        touch = np.einsum("nkd,nkd->nk", gap, gap) <= reach * reach
        ok = np.ones(len(centers), bool)
        rows = np.flatnonzero(touch.any(axis=1))
        if not len(rows):
            return ok
        close = np.flatnonzero(touch[rows].any(axis=0))
        first = np.concatenate([self._pairs[k][2] for k in close])
        second = np.concatenate([self._pairs[k][3] for k in close])
        near = centers[rows]
        gap = near[:, first] - near[:, second]
        reach = radii[first] + radii[second]
        ok[rows] = (np.einsum("nkd,nkd->nk", gap, gap) > reach * reach).all(axis=1)
        return ok


def _clear_of_box(centers: np.ndarray, frames: np.ndarray, half: np.ndarray,
                  radii: np.ndarray) -> np.ndarray:
    """``(N,)``: whether every sphere (centres ``(N, K, 3)``) misses the box of half extents
    ``half`` at ``frames`` (``(N, 4, 4)``)."""
    local = np.einsum("nji,nkj->nki", frames[:, :3, :3], centers - frames[:, None, :3, 3])
    gap = np.maximum(np.abs(local) - half, 0.0)
    return (np.einsum("nkd,nkd->nk", gap, gap) > radii * radii).all(axis=1)


def _clear(centers: np.ndarray, mid: np.ndarray, half: np.ndarray, radii: np.ndarray
           ) -> np.ndarray:
    """``(N, K)``: whether each sphere (centres ``(N, K, 3)``) misses its box."""
    gap = np.maximum(np.abs(centers - mid) - half, 0.0)
    return np.einsum("nkd,nkd->nk", gap, gap) > radii * radii


SWITCH = "STAMP_CERTIFICATE"
"""Environment variable: ``off`` leaves every state to PyBullet (the same answers, slower), to
rule the certificate out when chasing a problem, or to measure it."""

WARM_UP = 2000
"""States a process offers the certificate before it is built: building one costs about what
2,000 PyBullet checks do (25 ms), which a small problem's whole refinement may not make
(``stamp solve find_the_can``); until then the states are PyBullet's, in the same order."""
_offered = [0]


def _warming(a: Sequence[float], b: Sequence[float], n: int, steps: Sequence[int]
             ) -> np.ndarray:
    """The ``certify`` before :data:`WARM_UP`: counts the states and proves none."""
    _offered[0] += len(steps)
    return np.zeros(len(steps), bool)


def certify_for(world: World, held: HeldObject | None, carried: Sequence[tuple[str, Pose]],
                ignore: Iterable[int]):
    """What a checker passes to its motion checks as ``certify``: :func:`_warming` until the
    process has offered :data:`WARM_UP` states (or has a certificate already), then the
    certificate's ``motion``; ``None`` where there is none."""
    if os.environ.get(SWITCH, "").lower() == "off" or not supported(world.robot.spec):
        return None
    if _offered[0] < WARM_UP and not _cache:
        return _warming
    made = certificate(world, held, carried, ignore)
    return None if made is None else made.motion


_cache: weakref.WeakKeyDictionary[World, OrderedDict] = weakref.WeakKeyDictionary()
CACHED = 64
"""Certificates kept per world (by attachment and ignored bodies): refiners build a checker
per step, mostly for the same few attachments."""


def certificate(world: World, held: HeldObject | None, carried: Sequence[tuple[str, Pose]],
                ignore: Iterable[int]) -> FreeSpaceCertificate | None:
    """The certificate of a checker of ``world`` with that attachment, or ``None`` where the
    robot, the held object or a carried one cannot be covered by spheres (or :data:`SWITCH` is
    ``off``)."""
    if os.environ.get(SWITCH, "").lower() == "off":
        return None
    robot = robot_spheres(world)
    if robot is None:
        return None
    ignore = frozenset(ignore)
    key = (held, tuple(carried), ignore)
    kept = _cache.setdefault(world, OrderedDict())
    if key in kept:
        kept.move_to_end(key)
        return kept[key]
    riders = []
    if held is not None:
        if world.robot.ee_link is None:
            return None
        for name in (held.name, *(n for n, _ in carried)):
            cover = body_cover(world.bodies[name], world.client)
            if cover is None:
                return None
            riders.append(cover)
    made = FreeSpaceCertificate(world, robot, held, carried, ignore, riders)
    kept[key] = made
    if len(kept) > CACHED:
        kept.popitem(last=False)
    return made
