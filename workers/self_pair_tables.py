"""Joint-space tables of a robot's close self-collision pairs, for :mod:`workers.free_space`.

Links one or two joints apart (the Panda's wrist: ``panda_link5`` and ``panda_link7`` are 8 mm
apart at some wrist angles and 20 mm at most) are too close for sphere covers to tell apart, so
those pairs are judged in the joint space of the joints between them instead. A table covers
those joints' range with cells :data:`CELL_WIDTH` wide; a cell is *free* when PyBullet's
distance between the pair's hulls at the cell's centre, less how far the cell lets either link
move, is positive: turning joint ``k`` by ``d`` moves no point of the pair by more than
``reach_k * d`` (:mod:`workers.robot_spheres`). A state in a free cell is collision-free for
that pair; a state in a cell that is not is left to PyBullet.

Cells are judged on demand, with distances from a PyBullet client of its own holding the robot
alone (one per robot per process), so judging never moves the world's robot. Judging the cells a
few hundred motions visit takes a quarter of a second, so the tables of the robots the project
ships are judged whole beforehand (``python -m workers.self_pair_tables`` writes
:data:`SHIPPED`) and loaded when everything a cell depends on is the same: the URDF and the
collision meshes of the pair's links, PyBullet's API version, the pinned joints, the limits, the
reach and the width.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data

from common.scene import RobotSpec, Scene
from workers.world import World, build_world, connect

CELL_WIDTH = 0.025
"""Cell width (rad)."""
UNKNOWN, FREE, BLOCKED = 0, 1, 2
SHIPPED = Path(__file__).with_name("self_pair_tables.npz")
"""The tables judged beforehand, by key (:meth:`PairTable.key`)."""

_robot_alone: dict[RobotSpec, World] = {}
"""One world holding only the robot per robot spec, for the tables' distances."""
_shipped: list[dict[str, np.ndarray]] = []


def robot_alone(spec: RobotSpec) -> World:
    """A :class:`workers.world.World` in a client of its own with ``spec`` and nothing else."""
    world = _robot_alone.get(spec)
    if world is None:
        world = build_world(Scene(bodies=(), robot=spec), connect())
        _robot_alone[spec] = world
    return world


def _shipped_tables() -> dict[str, np.ndarray]:
    if not _shipped:
        _shipped.append(dict(np.load(SHIPPED)) if SHIPPED.exists() else {})
    return _shipped[0]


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
    files: tuple[str, ...] = ()  # the pair links' collision meshes, for the key
    cells: np.ndarray | None = field(default=None, repr=False)

    def _grid(self) -> np.ndarray:
        if self.cells is None:
            shape = tuple(max(1, math.ceil((hi - lo) / CELL_WIDTH)) for lo, hi in self.limits)
            shipped = _shipped_tables().get(self.key())
            if shipped is not None and shipped.shape == shape:
                self.cells = shipped.copy()
            else:
                self.cells = np.zeros(shape, dtype=np.int8)
        return self.cells

    def free(self, q: np.ndarray) -> np.ndarray:
        """For each row of ``q`` (``(N, joints)``): whether every pair of the table is surely
        clear there."""
        grid = self._grid()
        if not self.columns:
            if grid[()] == UNKNOWN:
                grid[()] = self._judge(())
            return np.full(len(q), grid[()] == FREE)
        values = q[:, self.columns]
        lows = np.array([lo for lo, _ in self.limits])
        highs = np.array([hi for _, hi in self.limits])
        result = np.zeros(len(q), dtype=bool)
        # a state beyond the limits has no cell: PyBullet judges it
        rows = np.flatnonzero(((values >= lows) & (values <= highs)).all(axis=1))
        cells = np.floor((values[rows] - lows) / CELL_WIDTH).astype(np.int64)
        cells = np.minimum(cells, np.array(grid.shape) - 1)
        keys = tuple(cells.T)
        state = grid[keys]
        unknown = state == UNKNOWN
        if unknown.any():
            for cell in {tuple(c) for c in cells[unknown].tolist()}:
                grid[cell] = self._judge(cell)
            state = grid[keys]
        result[rows[state == FREE]] = True
        return result

    def complete(self) -> np.ndarray:
        """Judge every cell (what :data:`SHIPPED` holds) and return the grid."""
        grid = self._grid()
        if not self.columns:
            if grid[()] == UNKNOWN:
                grid[()] = self._judge(())
            return grid
        for cell in zip(*np.nonzero(grid == UNKNOWN)):
            grid[cell] = self._judge(tuple(int(c) for c in cell))
        return grid

    def _judge(self, cell: tuple[int, ...]) -> int:
        """FREE if every pair is clear over the whole cell, else BLOCKED."""
        world = robot_alone(self.spec)
        cid, body = world.client, world.robot.body
        slack = 0.0
        for k, joint in enumerate(self.joints):
            lo, hi = self.limits[k]
            a = lo + cell[k] * CELL_WIDTH
            b = min(hi, a + CELL_WIDTH)
            p.resetJointState(body, joint, (a + b) / 2.0, physicsClientId=cid)
            slack += self.reach[k] * (b - a) / 2.0
        for link_a, link_b in self.pairs:
            points = p.getClosestPoints(body, body, slack + 0.01, link_a, link_b,
                                        physicsClientId=cid)
            if any(c[8] <= slack for c in points):
                return BLOCKED
        return FREE

    def key(self) -> str:
        """A digest of everything the cells depend on (see the module docstring)."""
        spec = self.spec
        digest = hashlib.sha256()
        for name in (spec.urdf.path if spec.urdf is not None else "", *self.files):
            path = Path(name)
            if not path.is_absolute():
                path = Path(pybullet_data.getDataPath()) / name
            digest.update(path.read_bytes() if path.is_file() else name.encode())
        described = {
            "pybullet": p.getAPIVersion(),  # importlib.metadata costs a worker 17 ms
            "scale": spec.urdf.scale if spec.urdf is not None else 1.0,
            "pinned": [list(v) for v in spec.fixed_joint_values],
            "joints": list(self.joints),
            "limits": [[round(v, 9) for v in lim] for lim in self.limits],
            "reach": [round(r, 9) for r in self.reach],
            "pairs": [list(pair) for pair in self.pairs],
            "width": CELL_WIDTH,
        }
        digest.update(json.dumps(described, sort_keys=True).encode())
        return digest.hexdigest()[:24]


def tables_for(spec: RobotSpec,
               pairs: Sequence[tuple[int, int, tuple[int, ...], tuple[float, ...]]],
               joints: Sequence[int], limits: Sequence[tuple[float, float]],
               meshes: Mapping[int, tuple[str, ...]]) -> list[PairTable]:
    """One table per set of planned joints among ``pairs`` (``(link_a, link_b, columns,
    reach)``: ``reach[k]`` bounds the metres either link moves relative to the other per radian
    of joint ``columns[k]``); ``joints`` maps a column to its PyBullet joint, ``limits`` to its
    range, ``meshes`` a link to its collision mesh files."""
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
    for table in tables.values():
        links = sorted({link for pair in table.pairs for link in pair})
        table.files = tuple(name for link in links for name in meshes.get(link, ()))
    return list(tables.values())


def write_shipped(specs: Sequence[RobotSpec]) -> dict[str, tuple[int, ...]]:
    """Judge every table of ``specs``' robots whole and write :data:`SHIPPED`; the keys and the
    grid shapes written."""
    from workers.robot_spheres import robot_spheres

    grids: dict[str, np.ndarray] = {}
    for spec in specs:
        robot = robot_spheres(robot_alone(spec))
        for table in robot.tables if robot is not None else ():
            grids[table.key()] = table.complete()
    np.savez_compressed(SHIPPED, **grids)
    _shipped.clear()
    return {key: grid.shape for key, grid in grids.items()}


if __name__ == "__main__":  # python -m workers.self_pair_tables
    from common.scene import panda_robot

    for key, shape in write_shipped([panda_robot(), panda_robot(mobile=True)]).items():
        print(f"{key}: {shape}")
    print(f"wrote {SHIPPED}")
