"""Forward kinematics of a PyBullet robot for many configurations at once, in NumPy.

:class:`ChainFK` reads the kinematic tree from the loaded body (``getJointInfo``,
``getDynamicsInfo``) and gives every link's URDF frame, the frame ``getLinkState(...)[4:6]``
reports, for a batch of joint vectors: what :mod:`workers.free_space` moves its spheres with. A
child's frame is its parent's, times the parent's inertial offset, times the joint's frame in the
parent's inertial frame, times the joint's motion. PyBullet's conventions: ``getJointInfo``'s
``parentFrameOrn`` is the inverse of the joint frame's rotation composed with the child's
inertial rotation, and its axis is in the child's inertial frame. Joints that are not planned
keep the values the body has when the model is built (the Panda's fingers).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as p

from workers.sphere_cover import transform


@dataclass(frozen=True)
class _Joint:
    parent: int
    pre: np.ndarray  # (4, 4): parent's URDF frame -> the joint's frame
    kind: int
    axis: np.ndarray  # unit vector in the joint's frame
    column: int  # index into the planned joint vector, -1 when not planned
    value: float  # the joint's value when not planned
    fixed: np.ndarray | None = None  # pre times the motion, for a joint that is not planned
    #: A revolute joint turning about its frame's z axis (every joint of the Panda): its motion
    #: is applied to two columns instead of by a matrix product.
    about_z: bool = False


class ChainFK:
    """Link frames of one body for batches of planned-joint vectors."""

    def __init__(self, body: int, client: int, active: Sequence[int]) -> None:
        n = p.getNumJoints(body, physicsClientId=client)
        inertial = {link: transform(*p.getDynamicsInfo(body, link, physicsClientId=client)[3:5])
                    for link in range(-1, n)}
        columns = {j: k for k, j in enumerate(active)}
        joints = []
        for j in range(n):
            info = p.getJointInfo(body, j, physicsClientId=client)
            parent = info[16]
            # parentFrameOrn is the inverse of the joint frame's rotation times the child's
            # inertial rotation; the axis is given in the child's inertial frame
            child_turn = inertial[j][:3, :3]
            x, y, z, w = info[15]
            pre = transform(info[14], (-x, -y, -z, w))
            pre[:3, :3] = pre[:3, :3] @ child_turn.T
            axis = child_turn @ np.asarray(info[13], dtype=float)
            norm = np.linalg.norm(axis)
            unit = axis / norm if norm > 0 else axis
            joint = _Joint(
                parent=parent,
                pre=inertial[parent] @ pre,
                kind=info[2],
                axis=unit,
                column=columns.get(j, -1),
                value=p.getJointState(body, j, physicsClientId=client)[0],
                about_z=info[2] == p.JOINT_REVOLUTE and bool(np.allclose(unit, (0, 0, 1))),
            )
            if joint.column < 0 or joint.kind not in (p.JOINT_REVOLUTE, p.JOINT_PRISMATIC):
                joint = _Joint(**{**joint.__dict__, "column": -1,
                                  "fixed": joint.pre @ _motion(joint, np.full(1, joint.value))[0]})
            joints.append(joint)
        self._joints = tuple(joints)
        #: The planned joints (PyBullet indices), in the order of the joint vector's columns.
        self.active = tuple(active)
        self.links = n
        #: For each link (and -1), the planned-joint columns its frame depends on.
        self.depends: dict[int, frozenset[int]] = {-1: frozenset()}
        for j, joint in enumerate(joints):
            own = {joint.column} if joint.column >= 0 else set()
            self.depends[j] = self.depends[joint.parent] | own

    def frames(self, q: np.ndarray, root: np.ndarray) -> np.ndarray:
        """``(N, links + 1, 4, 4)`` URDF frames, index ``link + 1`` (the root first), for planned
        joint vectors ``q`` (``(N, len(active))``) and root frames ``root`` (``(4, 4)`` or
        ``(N, 4, 4)``)."""
        count = len(q)
        # link-major, so that each link's (N, 4, 4) block is contiguous: a product with a
        # constant matrix is then one (4N x 4) @ (4 x 4) BLAS call
        out = np.empty((self.links + 1, count, 4, 4))
        out[0] = root
        for j, joint in enumerate(self._joints):
            parent = out[joint.parent + 1].reshape(-1, 4)
            frame = out[j + 1]
            if joint.fixed is not None:
                frame.reshape(-1, 4)[:] = parent @ joint.fixed
            elif joint.about_z:
                a = (parent @ joint.pre).reshape(count, 4, 4)
                values = q[:, joint.column]
                c, s = np.cos(values)[:, None], np.sin(values)[:, None]
                x, y = a[:, :, 0], a[:, :, 1]
                frame[:, :, 0] = x * c + y * s
                frame[:, :, 1] = y * c - x * s
                frame[:, :, 2:] = a[:, :, 2:]
            else:
                frame[:] = out[joint.parent + 1] @ (joint.pre @ _motion(joint, q[:, joint.column]))
        return out.transpose(1, 0, 2, 3)


def _motion(joint: _Joint, values: np.ndarray) -> np.ndarray:
    """``(N, 4, 4)``: the joint's own motion by ``values`` (a turn about or a slide along its
    axis; the identity for a fixed joint)."""
    m = np.zeros((len(values), 4, 4))
    m[:, 3, 3] = 1.0
    if joint.kind == p.JOINT_REVOLUTE:
        x, y, z = joint.axis
        k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
        s, c = np.sin(values), np.cos(values)
        m[:, :3, :3] = np.eye(3) + s[:, None, None] * k + (1.0 - c)[:, None, None] * (k @ k)
    else:
        m[:, :3, :3] = np.eye(3)
        if joint.kind == p.JOINT_PRISMATIC:
            m[:, :3, 3] = values[:, None] * joint.axis
    return m
