"""Pose algebra for manipulation: ``T_world_obj = T_world_ee * grasp`` and friends.

Poses are :class:`common.concrete_state.Pose` (position in metres, quaternion ``(x, y, z, w)``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pybullet as p

from common.concrete_state import Pose

Vec3 = tuple[float, float, float]


def multiply(a: Pose, b: Pose) -> Pose:
    """The composition ``a * b`` (``b`` expressed in ``a``'s frame)."""
    pos, orn = p.multiplyTransforms(a.position, a.orientation, b.position, b.orientation)
    return Pose(pos, orn)


def invert(a: Pose) -> Pose:
    """The inverse transform of ``a``."""
    pos, orn = p.invertTransform(a.position, a.orientation)
    return Pose(pos, orn)


def shifted(pose: Pose, direction: Sequence[float], distance: float) -> Pose:
    """``pose`` moved by ``distance`` along the world ``direction``, orientation kept."""
    return Pose(tuple(c + distance * d for c, d in zip(pose.position, direction)),
                pose.orientation)


def axes(orientation: Sequence[float]) -> np.ndarray:
    """The rotation matrix of a quaternion: its columns are the frame's x, y and z axes."""
    return np.array(p.getMatrixFromQuaternion(tuple(orientation)), dtype=float).reshape(3, 3)


def quaternion_from_axes(x: Sequence[float], y: Sequence[float], z: Sequence[float]
                         ) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of the rotation whose columns are the unit axes ``x, y, z``."""
    m = np.column_stack([x, y, z]).astype(float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = (s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s)
    norm = math.sqrt(sum(c * c for c in q))
    return tuple(float(c / norm) for c in q)


def yaw_turned(pose: Pose, yaw: float) -> Pose:
    """``pose`` turned by ``yaw`` rad about the world z axis through its own origin."""
    turn = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    _, orn = p.multiplyTransforms((0, 0, 0), turn, (0, 0, 0), pose.orientation)
    return Pose(pose.position, orn)
