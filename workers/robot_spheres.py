"""A world's robot as spheres: the part of :mod:`workers.free_space` every checker shares.

:func:`robot_spheres` builds, once per world, the sphere cover of every link (and of a mobile
arm's platform), a ball around each part's spheres, the self-collision pairs PyBullet checks
(split into those spheres judge and those joint-space tables judge,
:mod:`workers.self_pair_tables`), and how fast each part can move: ``rho[part, joint]``
bounds the metres any point of the part moves per radian of that planned joint (its distance
from the joint's axis, bounded by the joint origins on the way and the cover): how far a
table's cell lets its links move.
"""

from __future__ import annotations

import dataclasses
import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as p

from common.scene import RobotSpec
from workers.batch_fk import ChainFK
from workers.self_pair_tables import PairTable, tables_for
from workers.sphere_cover import Spheres, link_cover, shape_cover, transform
from workers.world import World

TABLE_SHARE = 0.02
"""A self pair whose sphere covers overlap in more than this share of random configurations,
and whose relative pose depends on at most two planned joints, is judged by a table."""
SAMPLES = 200
"""Random configurations drawn (seeded) to measure that share."""
PLATFORM = -2
"""The part key of a mobile arm's platform (links are keyed by PyBullet link index)."""


@dataclass(frozen=True)
class Part:
    """A rigid set of spheres: the indices of its spheres and of its ball."""

    spheres: np.ndarray
    ball: int


def ball_around(spheres: Spheres) -> tuple[np.ndarray, float]:
    """A sphere containing all of ``spheres``, centred on their mean."""
    center = spheres.centers.mean(axis=0)
    return center, float((np.linalg.norm(spheres.centers - center, axis=1)
                          + spheres.radii).max())


def sphere_pairs(a: Part, b: Part) -> tuple[int, int, np.ndarray, np.ndarray]:
    """Two parts' balls and every pair of their spheres."""
    first, second = np.meshgrid(a.spheres, b.spheres, indexing="ij")
    return a.ball, b.ball, first.ravel(), second.ravel()


@dataclass(frozen=True, eq=False)
class RobotSpheres:
    """One world's robot as spheres (see the module docstring). Spheres and balls are rows of
    ``homogeneous`` (each in its frame, a 1 appended): the spheres first, then the balls."""

    fk: ChainFK
    base_dims: int
    root: np.ndarray | None  # the bolted root's URDF frame; None for a mobile base
    z0: float
    platform_offset: np.ndarray
    radii: np.ndarray  # (S,)
    parts: dict[int, Part]  # by link (-1 the root, PLATFORM the platform)
    homogeneous: np.ndarray  # (S + balls, 4)
    frames_of: np.ndarray  # (S + balls,): the frame index of each row
    ball_radii: np.ndarray
    pairs: tuple[tuple[int, int, np.ndarray, np.ndarray], ...]  # judged by spheres
    tables: tuple[PairTable, ...]
    #: A mobile arm's platform box as PyBullet holds it: half extents and its frame in the
    #: platform's; its pairs with the links are judged against the box itself, not its cover
    #: (a box is poorly covered by spheres, and the arm stands 1 mm above it).
    platform_box: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def spheres(self) -> int:
        """How many spheres the robot has (rows of ``homogeneous`` before the balls)."""
        return len(self.radii)

    def root_frames(self, q: np.ndarray) -> np.ndarray:
        """The root link's URDF frames for configuration rows ``q``."""
        if self.root is not None:
            return self.root
        x, y, yaw = q[:, 0], q[:, 1], q[:, 2]
        c, s = np.cos(yaw), np.sin(yaw)
        out = np.zeros((len(q), 4, 4))
        out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = c, -s, s, c
        out[:, 2, 2] = out[:, 3, 3] = 1.0
        out[:, 0, 3], out[:, 1, 3], out[:, 2, 3] = x, y, self.z0
        return out

    def frames(self, q: np.ndarray) -> np.ndarray:
        """``(N, links + 2, 4, 4)``: every link's frame (the root first) and the platform's."""
        root = self.root_frames(q)
        links = self.fk.frames(q[:, self.base_dims:], root)
        platform = root if root.ndim == 3 else np.broadcast_to(root, (len(q), 4, 4))
        return np.concatenate([links, (platform @ self.platform_offset)[:, None]], axis=1)

    def centers(self, frames: np.ndarray) -> np.ndarray:
        """``(N, S + balls, 3)``: the spheres' and balls' centres in the world."""
        return np.einsum("nsij,sj->nsi", frames[:, self.frames_of, :3, :], self.homogeneous,
                         optimize=True)


_cache: weakref.WeakKeyDictionary[World, RobotSpheres | None] = weakref.WeakKeyDictionary()


def robot_spheres(world: World) -> RobotSpheres | None:
    """The world's robot as spheres, built on first use; ``None`` for a robot that is not a
    URDF arm (bolted or mobile) or has a shape spheres cannot cover."""
    if world not in _cache:
        _cache[world] = _build(world)
    return _cache[world]


def supported(spec: RobotSpec) -> bool:
    """Whether a robot can have spheres at all: a URDF arm, bolted or mobile."""
    return spec.urdf is not None and spec.kind in ("fixed", "mobile")


def _build(world: World) -> RobotSpheres | None:
    robot, cid = world.robot, world.client
    spec = robot.spec
    if not supported(spec):
        return None
    body = robot.body
    n_links = p.getNumJoints(body, physicsClientId=cid)
    covers: dict[int, Spheres] = {}
    for link in range(-1, n_links):
        cover = link_cover(body, link, cid)
        if cover is None:
            return None
        if len(cover):
            covers[link] = cover
    offset = transform(spec.platform_offset.position, spec.platform_offset.orientation)
    platform_box = None
    if robot.platform is not None:
        data = p.getCollisionShapeData(robot.platform, -1, physicsClientId=cid)[0]
        platform = shape_cover(data)
        if platform is None or data[2] != p.GEOM_BOX:
            return None
        covers[PLATFORM] = platform
        platform_box = (np.asarray(data[3], dtype=float) / 2.0, transform(data[5], data[6]))
    fk = ChainFK(body, cid, robot.joint_indices)
    root = None
    if spec.kind == "fixed":
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        inertial = transform(*p.getDynamicsInfo(body, -1, physicsClientId=cid)[3:5])
        root = transform(pos, orn) @ np.linalg.inv(inertial)
    keys = sorted(covers)
    radii = np.concatenate([covers[k].radii for k in keys])
    parts, ball_centers, ball_radii, ball_frames = {}, [], [], []
    start = 0
    for i, k in enumerate(keys):
        index = np.arange(start, start + len(covers[k]))
        start += len(covers[k])
        center, radius = ball_around(covers[k])
        parts[k] = Part(index, i)
        ball_centers.append(center)
        ball_radii.append(radius)
        ball_frames.append(n_links + 1 if k == PLATFORM else k + 1)
    centers = np.vstack([np.concatenate([covers[k].centers for k in keys]), ball_centers])
    frames_of = np.concatenate([[f for k, f in zip(keys, ball_frames)
                                 for _ in range(len(covers[k]))], ball_frames]).astype(int)
    homogeneous = np.hstack([centers, np.ones((len(centers), 1))])
    partial = RobotSpheres(fk, spec.base_dims, root, spec.base_pose.position[2], offset, radii,
                           parts, homogeneous, frames_of, np.asarray(ball_radii), (), (),
                           platform_box)
    pairs, table_pairs = _split_self_pairs(world, partial, keys)
    tables = []
    if table_pairs:
        chains = _chains(world, fk, n_links)
        rho = {k: _rho(fk, chains, k, covers[k]) for k in keys}
        joints = robot.joint_indices
        base = spec.base_dims
        rows = [(a, b, cols, tuple(max(rho[a][c], rho[b][c]) for c in cols))
                for a, b, cols in table_pairs]
        meshes = {link: tuple(d[4].decode() for d in p.getCollisionShapeData(
            body, link, physicsClientId=cid)) for a, b, _ in table_pairs for link in (a, b)}
        tables = tables_for(spec, rows, joints, robot.limits[base:], meshes)
    return dataclasses.replace(partial, pairs=tuple(pairs), tables=tuple(tables))


def _chains(world: World, fk: ChainFK, n_links: int) -> dict[int, dict[int, float]]:
    """For each link, the distance (config-invariant) from its frame's origin to each ancestor
    joint's origin (and the root's, -1), summed over the joint origins on the way."""
    cid, body = world.client, world.robot.body
    frames = fk.frames(np.zeros((1, len(fk.active))), np.eye(4))[0]
    origin = {link: frames[link + 1, :3, 3] for link in range(-1, n_links)}
    parent = {j: p.getJointInfo(body, j, physicsClientId=cid)[16] for j in range(n_links)}
    chains: dict[int, dict[int, float]] = {}
    for link in range(n_links):
        distances, total, here = {link: 0.0}, 0.0, link
        while here != -1:
            up = parent[here]
            total += float(np.linalg.norm(origin[here] - origin[up]))
            distances[up] = total
            here = up
        chains[link] = distances
    return chains


def _rho(fk: ChainFK, chains: dict[int, dict[int, float]], key: int, cover: Spheres
         ) -> np.ndarray:
    """The ``rho`` row of one part (see the module docstring): none for the root and the
    platform, which no joint moves."""
    row = np.zeros(len(fk.active))
    if key in (-1, PLATFORM):
        return row
    reach = float((np.linalg.norm(cover.centers, axis=1) + cover.radii).max())
    for joint, distance in chains.get(key, {}).items():
        if joint in fk.active:
            row[fk.active.index(joint)] = distance + reach
    return row


def _checked_self_pairs(world: World, keys: Sequence[int]) -> list[tuple[int, int]]:
    """The link pairs PyBullet checks for self-collision: all but parent and child and the
    spec's disabled pairs (the platform's, with every link but the root, are judged apart)."""
    robot, cid = world.robot, world.client
    spec = robot.spec
    disabled = {frozenset((robot.link_index[a], robot.link_index[b]))
                for a, b in spec.disabled_collisions}
    parent = {j: p.getJointInfo(robot.body, j, physicsClientId=cid)[16] for j in keys if j >= 0}
    pairs = []
    for i, a in enumerate(keys):
        for b in keys[i + 1:]:
            if PLATFORM in (a, b):
                continue
            if (spec.self_collision and frozenset((a, b)) not in disabled
                  and parent.get(b) != a and parent.get(a) != b):
                pairs.append((a, b))
    return pairs


def _split_self_pairs(world: World, robot: RobotSpheres, keys: Sequence[int]):
    """The sphere pairs of the self pairs spheres judge, and the ``(a, b, columns)`` of those a
    table judges (see :data:`TABLE_SHARE`)."""
    rng = np.random.default_rng(0)
    limits = np.array(world.robot.limits)
    q = rng.uniform(limits[:, 0], limits[:, 1], size=(SAMPLES, len(limits)))
    centers = robot.centers(robot.frames(q))
    depends = robot.fk.depends
    revolute = {c for c, j in enumerate(world.robot.joint_indices)
                if p.getJointInfo(world.robot.body, j, physicsClientId=world.client)[2]
                == p.JOINT_REVOLUTE}
    spheres, tables = [], []
    for a, b in _checked_self_pairs(world, keys):
        pair = sphere_pairs(robot.parts[a], robot.parts[b])
        ia, ib = pair[2], pair[3]
        gap = np.linalg.norm(centers[:, ia] - centers[:, ib], axis=-1)
        overlap = (gap <= robot.radii[ia] + robot.radii[ib]).any(axis=1).mean()
        columns = tuple(sorted(depends.get(a, frozenset()) ^ depends.get(b, frozenset())))
        if overlap > TABLE_SHARE and len(columns) <= 2 and set(columns) <= revolute:
            tables.append((a, b, columns))
        else:
            spheres.append(pair)
    return spheres, tables
