"""Draw every Keva structure (``domains/keva/structures``) as built: ``docs/images/keva-<name>.png``.

Each picture is a table top (a grey box) with the structure's planks in wood colours (two shades
taken in turn, so neighbouring planks stay apart), seen from a three-quarter view, rendered by
PyBullet's software renderer (``ER_TINY_RENDERER``, DIRECT mode: no display needed) and written
by :func:`workers.render.write_png`.

Usage: ``python bench/render_keva_structures.py [--out docs/images] [--width 320] [--height 240]
[NAME ...]`` (no names: every structure).
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import pybullet as p  # noqa: E402

from common.concrete_state import Pose  # noqa: E402
from domains.keva.structure import (  # noqa: E402
    PLANK_BOX,
    Structure,
    load_structure,
    structure_names,
)
from workers.render import write_png  # noqa: E402

WOOD = ((0.80, 0.62, 0.40, 1.0), (0.70, 0.52, 0.32, 1.0))
TABLE = (0.55, 0.57, 0.60, 1.0)
TABLE_HALF = (0.12, 0.12, 0.01)


def _box(client: int, half: tuple[float, float, float], pose: Pose, rgba) -> int:
    visual = p.createVisualShape(p.GEOM_BOX, halfExtents=list(half), rgbaColor=list(rgba),
                                 physicsClientId=client)
    return p.createMultiBody(0.0, -1, visual, list(pose.position), list(pose.orientation),
                             physicsClientId=client)


def _corners(structure: Structure) -> list[tuple[float, float, float]]:
    """World corners of every plank of ``structure`` (table top at the origin)."""
    points = []
    for i in range(len(structure.planks)):
        pose = structure.plank_pose(i, Pose())
        for signs in itertools.product((-1.0, 1.0), repeat=3):
            local = tuple(s * h for s, h in zip(signs, PLANK_BOX.half_extents))
            pos, _ = p.multiplyTransforms(pose.position, pose.orientation, local, (0, 0, 0, 1))
            points.append(pos)
    return points


def render(structure: Structure, width: int, height: int) -> bytes:
    """RGB pixels (rows top to bottom) of ``structure`` on a table top."""
    client = p.connect(p.DIRECT)
    try:
        _box(client, TABLE_HALF, Pose((0.0, 0.0, -TABLE_HALF[2])), TABLE)
        for i, plank in enumerate(structure.planks):
            _box(client, PLANK_BOX.half_extents, plank, WOOD[i % 2])
        corners = _corners(structure)
        low = [min(c[k] for c in corners) for k in range(3)]
        high = [max(c[k] for c in corners) for k in range(3)]
        target = [(lo + hi) / 2 for lo, hi in zip(low, high)]
        radius = max(0.5 * math.dist(low, high), 0.05)
        fov = 40.0
        distance = 1.25 * radius / math.tan(math.radians(fov / 2))
        view = p.computeViewMatrixFromYawPitchRoll(target, distance, 35.0, -28.0, 0.0, 2,
                                                   physicsClientId=client)
        projection = p.computeProjectionMatrixFOV(fov, width / height, distance / 20,
                                                  distance * 4, physicsClientId=client)
        _, _, rgba, _, _ = p.getCameraImage(width, height, view, projection,
                                            lightDirection=[0.6, -0.3, 1.0], shadow=1,
                                            renderer=p.ER_TINY_RENDERER, physicsClientId=client)
    finally:
        p.disconnect(physicsClientId=client)
    pixels = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)
    return pixels[:, :, :3].tobytes()


def main(names: list[str], out: Path, width: int, height: int) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name in names or structure_names():
        path = out / f"keva-{name}.png"
        write_png(path, render(load_structure(name), width, height), width, height)
        print(f"{path} {path.stat().st_size // 1024} KB")
        written.append(path)
    return written


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="structures to draw (default: all)")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=240)
    args = parser.parse_args()
    main(args.names, args.out, args.width, args.height)
