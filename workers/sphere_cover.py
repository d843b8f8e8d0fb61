"""Spheres that enclose a body's collision geometry as PyBullet holds it: the broad-phase model of
:mod:`workers.free_space`.

Bullet collides a URDF mesh as the convex hull of its vertices (grown by a collision margin of
about 1 mm), a box as a box, a cylinder as a cylinder. Each shape here is covered by the spheres of
one capsule: a segment along the shape's principal axis and the smallest radius ``r`` that
contains every vertex. A capsule is convex, so it contains the hull of the vertices it contains.
Spheres of radius ``sqrt(r**2 + (s / 2)**2)`` centred on the segment at most ``s`` apart, both
ends included, cover the capsule. Every radius is then grown by :data:`SPHERE_PAD`, which
exceeds the margins Bullet adds, so a sphere cover clear of an obstacle means no contact there.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import pybullet as p

SPHERE_PAD = 0.004
"""Metres added to every sphere: more than Bullet's convex margin (1 mm) plus the penetration a
contact must exceed to count (1 mm) plus float noise."""
SPACING = 1.0
"""Sphere spacing along a capsule's segment, as a fraction of its radius (radii grow by
``sqrt(1 + SPACING**2 / 4)``, about 4%)."""


@dataclass(frozen=True)
class Spheres:
    """Sphere centres (``(k, 3)``, in some body frame) and radii (``(k,)``)."""

    centers: np.ndarray
    radii: np.ndarray

    @staticmethod
    def concat(parts: list[Spheres]) -> Spheres:
        """All the spheres of ``parts``."""
        if not parts:
            return Spheres(np.zeros((0, 3)), np.zeros(0))
        return Spheres(np.concatenate([s.centers for s in parts]),
                       np.concatenate([s.radii for s in parts]))

    def __len__(self) -> int:
        return len(self.radii)


def capsule_cover(points: np.ndarray, pad: float = SPHERE_PAD) -> Spheres:
    """Spheres covering the convex hull of ``points`` (``(n, 3)``) through its enclosing capsule
    along the principal axis (see the module docstring)."""
    center = points.mean(axis=0)
    rel = points - center
    if len(points) > 1 and np.ptp(rel, axis=0).max() > 0:
        axis = np.linalg.svd(rel, full_matrices=False)[2][0]
    else:
        axis = np.array([0.0, 0.0, 1.0])
    along = rel @ axis
    across = np.linalg.norm(rel - np.outer(along, axis), axis=1)
    radius = float(across.max())
    reach = np.sqrt(np.maximum(radius * radius - across * across, 0.0))
    lo, hi = float((along + reach).min()), float((along - reach).max())
    if hi < lo:  # every point within the radius of one spot of the axis
        lo = hi = (lo + hi) / 2.0
    return _segment_cover(center + lo * axis, center + hi * axis, radius, pad)


def _segment_cover(a: np.ndarray, b: np.ndarray, radius: float, pad: float) -> Spheres:
    """Spheres covering the capsule of segment ``a-b`` and ``radius``."""
    length = float(np.linalg.norm(b - a))
    # a thin shape gets a fatter capsule (still containing it) rather than thousands of spheres
    radius = max(radius, 1e-4, length / 32.0)
    count = 1 if length == 0.0 else math.ceil(length / (SPACING * radius)) + 1
    step = length / (count - 1) if count > 1 else 0.0
    big = math.sqrt(radius * radius + (step / 2.0) ** 2)
    t = np.linspace(0.0, 1.0, count) if count > 1 else np.zeros(1)
    centers = a[None, :] + t[:, None] * (b - a)[None, :]
    return Spheres(centers, np.full(count, big + pad))


@functools.lru_cache(maxsize=64)
def _obj_vertices(path: str) -> np.ndarray:
    """The vertices (``v`` lines) of a Wavefront OBJ file."""
    with open(path, encoding="utf-8", errors="replace") as f:
        rows = [line[2:] for line in f if line.startswith("v ")]
    if not rows:
        raise ValueError(f"{path}: no vertices")
    try:  # one parse for the whole file
        return np.array(" ".join(rows).split(), dtype=float).reshape(len(rows), -1)[:, :3]
    except ValueError:  # lines of different lengths (some with a w or a colour)
        return np.array([[float(t) for t in row.split()[:3]] for row in rows])


def transform(position, orientation) -> np.ndarray:
    """The 4x4 homogeneous matrix of a PyBullet pose (position, ``xyzw`` quaternion)."""
    m = np.eye(4)
    m[:3, :3] = np.asarray(p.getMatrixFromQuaternion(orientation)).reshape(3, 3)
    m[:3, 3] = position
    return m


def shape_cover(data: tuple, pad: float = SPHERE_PAD) -> Spheres | None:
    """Spheres covering one entry of ``getCollisionShapeData``, in the frame the entry's local
    pose is given in (a link's inertial frame); ``None`` for a shape it cannot cover (a plane, a
    heightfield)."""
    kind, dims, filename = data[2], data[3], data[4]
    local = transform(data[5], data[6])
    if kind == p.GEOM_MESH:
        points = _obj_vertices(filename.decode()) * np.asarray(dims)
        spheres = capsule_cover(points, pad)
    elif kind == p.GEOM_BOX:
        half = np.asarray(dims) / 2.0
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        spheres = capsule_cover(corners * half, pad)
    elif kind == p.GEOM_SPHERE:
        spheres = Spheres(np.zeros((1, 3)), np.array([dims[0] + pad]))
    elif kind in (p.GEOM_CYLINDER, p.GEOM_CAPSULE):
        height, radius = dims[0], dims[1]
        half = np.array([0.0, 0.0, height / 2.0])
        spheres = _segment_cover(-half, half, radius, pad)
    else:
        return None
    centers = spheres.centers @ local[:3, :3].T + local[:3, 3]
    return Spheres(centers, spheres.radii)


def _shapes_cover(body: int, link: int, client: int, pad: float) -> Spheres | None:
    """Spheres covering every collision shape of ``link``, in its inertial frame (the frame
    ``getCollisionShapeData`` gives each shape's pose in); ``None`` if one cannot be covered."""
    parts = []
    for data in p.getCollisionShapeData(body, link, physicsClientId=client):
        cover = shape_cover(data, pad)
        if cover is None:
            return None
        parts.append(cover)
    return Spheres.concat(parts)


def link_cover(body: int, link: int, client: int, pad: float = SPHERE_PAD
               ) -> Spheres | None:
    """Spheres covering every collision shape of ``link`` of ``body``, in the link's URDF frame
    (what ``getLinkState(...)[4:6]`` gives; a body's root: its base frame as the URDF states it).
    Empty for a link without collision shapes; ``None`` if a shape cannot be covered."""
    cover = _shapes_cover(body, link, client, pad)
    if cover is None:
        return None
    inertial = transform(*p.getDynamicsInfo(body, link, physicsClientId=client)[3:5])
    return Spheres(cover.centers @ inertial[:3, :3].T + inertial[:3, 3], cover.radii)


def body_cover(body: int, client: int, pad: float = SPHERE_PAD) -> Spheres | None:
    """Spheres covering a one-link body, in the frame ``resetBasePositionAndOrientation`` sets
    (its inertial frame); ``None`` for a body with links or an uncoverable shape."""
    if p.getNumJoints(body, physicsClientId=client):
        return None
    return _shapes_cover(body, -1, client, pad)
