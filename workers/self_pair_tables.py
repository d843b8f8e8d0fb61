"""Joint-space tables of a robot's close self-collision pairs, for :mod:`workers.free_space`.

Links one or two joints apart (the Panda's wrist: ``panda_link5`` and ``panda_link7`` are 8 mm
apart at some wrist angles and 20 mm at most) are too close for sphere covers to tell apart, so
those pairs are judged in the joint space of the joints between them instead. A table covers
those joints' range with cells; a cell is *free* when PyBullet's distance between the pair's
hulls at the cell's centre, less how far the cell lets either link move, is positive:
turning joint ``k`` by ``d`` moves no point of the pair by more than ``L_k * d``, where ``L_k``
bounds the distance of the moving link's points from the joint's axis (the joint origins along
the way and the link's sphere cover). A state in a free cell is collision-free for that pair.

Cells are judged on demand, coarse first: a cell 0.2 rad wide that is not free is split, down
to :data:`CELL_WIDTHS`'s last; a state whose finest cell is not free is left to PyBullet. The
distances come from a PyBullet client of their own holding the robot alone (one per robot per
process), so judging a cell never moves the world's robot.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from common.scene import RobotSpec, Scene

CELL_WIDTHS = (0.1, 0.025)
"""Cell widths (rad) from the coarsest level to the finest."""
UNKNOWN, FREE, SPLIT = 0, 1, 2

_robot_alone: dict[RobotSpec, object] = {}
"""One world holding only the robot per robot spec, for the tables' distances."""


def robot_alone(spec: RobotSpec):
    """A :class:`workers.world.World` in a client of its own with ``spec`` and nothing else."""
    world = _robot_alone.get(spec)
    if world is None:
        from workers.world import build_world, connect

        world = build_world(Scene(bodies=(), robot=spec), connect())
        _robot_alone[spec] = world
    return world


@dataclass
class PairTable:
    """The pairs of links whose relative pose depends on the same planned joints ``columns``
    (indices into the joint vector, 0 to 2 of them), judged together."""

    spec: RobotSpec
    joints: tuple[int, ...]  # PyBullet joint indices of ``columns``
    columns: tuple[int, ...]
    limits: tuple[tuple[float, float], ...]
    reach: tuple[float, ...]  # metres moved per radian of each joint, at most
    pairs: list[tuple[int, int]] = field(default_factory=list)
    _levels: list[np.ndarray] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        for width in CELL_WIDTHS:
            shape = tuple(max(1, math.ceil((hi - lo) / width)) for lo, hi in self.limits)
            self._levels.append(np.zeros(shape, dtype=np.int8))

    def free(self, q: np.ndarray) -> np.ndarray:
        """For each row of ``q`` (``(N, dof)``): whether every pair of the table is certainly
        clear there."""
        count = len(q)
        if not self.columns:
            return np.full(count, self._judge(0, ()) == FREE)
        values = q[:, self.columns]
        lows = np.array([lo for lo, _ in self.limits])
        highs = np.array([hi for _, hi in self.limits])
        result = np.zeros(count, dtype=bool)
        # a state beyond the limits has no cell: PyBullet judges it
        open_rows = np.flatnonzero(((values >= lows) & (values <= highs)).all(axis=1))
        for level, width in enumerate(CELL_WIDTHS):
            table = self._levels[level]
            cells = np.floor((values[open_rows] - lows) / width).astype(np.int64)
            cells = np.clip(cells, 0, np.array(table.shape) - 1)
            keys = tuple(cells.T)
            state = table[keys]
            for cell in {tuple(c) for c in cells[state == UNKNOWN].tolist()}:
                table[cell] = self._judge(level, cell)
            state = table[keys]
            result[open_rows[state == FREE]] = True
            open_rows = open_rows[state == SPLIT]
            if not len(open_rows):
                break
        return result

    def _judge(self, level: int, cell: tuple[int, ...]) -> int:
        """FREE if every pair is clear over the whole cell, else SPLIT (a cell of the finest
        level that is not free is SPLIT too: its states are left to PyBullet)."""
        width = CELL_WIDTHS[level]
        world = robot_alone(self.spec)
        cid, body = world.client, world.robot.body
        slack = 0.0
        for k, joint in enumerate(self.joints):
            lo, hi = self.limits[k]
            a = lo + cell[k] * width
            b = min(hi, a + width)
            p.resetJointState(body, joint, (a + b) / 2.0, physicsClientId=cid)
            slack += self.reach[k] * (b - a) / 2.0
        for link_a, link_b in self.pairs:
            points = p.getClosestPoints(body, body, slack + 0.01, link_a, link_b,
                                        physicsClientId=cid)
            if any(c[8] <= slack for c in points):
                return SPLIT
        return FREE


def tables_for(spec: RobotSpec,
               pairs: Sequence[tuple[int, int, tuple[int, ...], tuple[float, ...]]],
               joints: Sequence[int], limits: Sequence[tuple[float, float]]) -> list[PairTable]:
    """One table per set of planned joints among ``pairs`` (``(link_a, link_b, columns,
    reach)``: ``reach[k]`` bounds the metres either link moves relative to the other per radian
    of joint ``columns[k]``); ``joints`` maps a column to its PyBullet joint, ``limits`` to its
    range."""
    tables: dict[tuple[int, ...], PairTable] = {}
    for link_a, link_b, columns, reach in pairs:
        table = tables.get(columns)
        if table is None:
            table = PairTable(spec, tuple(joints[c] for c in columns), columns,
                              tuple(limits[c] for c in columns), tuple(reach))
            tables[columns] = table
        else:
            table.reach = tuple(max(r, s) for r, s in zip(table.reach, reach))
        table.pairs.append((link_a, link_b))
    return list(tables.values())
