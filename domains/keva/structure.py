"""Keva structures as data: the ordered target poses of the planks a robot builds them from.

A Keva plank is a box of :data:`PLANK_SIZE` (11.4 x 1.9 x 0.64 cm). Its local frame: origin at
its centre, x along the 11.4 cm length, y along the 1.9 cm width, z along the 0.64 cm thickness.

A structure file (``structures/<name>.json``) holds ``name``, ``description`` and ``planks``, a
list of plank target poses, each ``{"xyz": [x, y, z], "rpy_deg": [roll, pitch, yaw]}``:

- ``xyz``: the plank's centre in metres, in the *structure frame*: origin at the centre of the
  table-top surface under the structure, z up;
- ``rpy_deg``: its orientation in degrees, fixed-axis roll about x, then pitch about y, then yaw
  about z (PyBullet's ``getQuaternionFromEuler``). ``[0, 0, yaw]`` is a plank lying flat on its
  11.4 x 1.9 face (0.64 cm tall), its length at ``yaw`` from the x axis; ``[0, 90, yaw]`` is a
  plank standing on end (11.4 cm tall, its 1.9 cm width along the yawed y axis).

The order of ``planks`` is the build order: plank ``i`` is placed after planks ``0..i-1``, so
every prefix of the list must stand on its own (``tests/domains/test_keva_structures.py`` runs
:mod:`workers.stability` on the prefixes).

Why the towers lie flat: a plank flat on its 1.9 cm face has a base three times as wide as it is
tall, so a layer rests on the one below over two 1.9 x 1.9 cm crossings and a slightly misplaced
plank still stands; on its 0.64 cm edge it would be a 1.9 cm tall wall on a 0.64 cm base, which
tips over at 17 degrees of tilt (against 71 flat) and would need both planks of the layer below
before the first of a layer stands. The two planks of a tower layer are 8 cm apart centre to
centre, so the layer above (turned 90 degrees) crosses them 1.2 cm in from its ends: each upper
plank rests on both lower ones with its centre of mass halfway between them.

This module is the domain's abstract side: plain data, no simulator.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from common.concrete_state import Pose, Quat
from common.scene import Box

PLANK_SIZE: tuple[float, float, float] = (0.114, 0.019, 0.0064)
"""A Keva plank's full extents (m): length, width, thickness (its local x, y, z)."""
PLANK_BOX = Box((PLANK_SIZE[0] / 2, PLANK_SIZE[1] / 2, PLANK_SIZE[2] / 2))
"""A plank as a :class:`~common.scene.Box` (half extents)."""

STRUCTURES_DIR = Path(__file__).with_name("structures")
"""Where the bundled structure files are: ``<name>.json``."""

_PLANK_FIELDS = ("xyz", "rpy_deg")


@dataclass(frozen=True)
class Structure:
    """A Keva structure: ``planks`` are the plank target poses in the structure frame (origin
    at the centre of the table-top surface under it, z up), in build order."""

    name: str
    description: str
    planks: tuple[Pose, ...]

    def plank_pose(self, i: int, table_top: Pose) -> Pose:
        """World pose of plank ``i`` when the structure frame is at ``table_top`` (a pose on the
        table's top surface, z up)."""
        return table_top.compose(self.planks[i])


def quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> Quat:
    """Quaternion (x, y, z, w) of fixed-axis roll, pitch, yaw (rad): ``Rz(yaw) Ry(pitch)
    Rx(roll)``, as PyBullet's ``getQuaternionFromEuler``."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def structure_names() -> tuple[str, ...]:
    """Names of the bundled structures, sorted."""
    return tuple(sorted(path.stem for path in STRUCTURES_DIR.glob("*.json")))


def load_structure(name_or_path: str | Path) -> Structure:
    """A bundled structure by name (``"tower-12"``) or a structure file by path (anything
    ending in ``.json`` or holding a path separator); a one-line ``ValueError`` naming the file
    and the field for a bad file or an unknown name."""
    text = str(name_or_path)
    if isinstance(name_or_path, Path) or text.endswith(".json") or "/" in text or "\\" in text:
        path = Path(name_or_path)
    else:
        names = structure_names()
        if text not in names:
            raise ValueError(f"unknown Keva structure {text!r}; known: {', '.join(names)}")
        path = STRUCTURES_DIR / f"{text}.json"
    try:
        data = json.loads(path.read_text("utf-8"))
    except OSError as error:
        raise ValueError(f"{path}: cannot read: {error.strerror or error}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        reason = str(error).splitlines()[0]
        raise ValueError(f"{path}: not a JSON file: {reason}") from None
    return structure_from_plain(data, str(path))


def structure_from_plain(data: object, source: str) -> Structure:
    """A :class:`Structure` from a file's parsed JSON; ``source`` names the file in errors."""
    if not isinstance(data, dict):
        raise ValueError(f"{source}: expected a JSON object, got {type(data).__name__}")
    for key in ("name", "description", "planks"):
        if key not in data:
            raise ValueError(f"{source}: missing field {key!r}")
    for key in ("name", "description"):
        if not isinstance(data[key], str) or not data[key].strip():
            raise ValueError(f"{source}: field {key!r} must be a non-empty string")
    planks = data["planks"]
    if not isinstance(planks, list) or not planks:
        raise ValueError(f"{source}: field 'planks' must be a non-empty list")
    return Structure(data["name"], data["description"],
                     tuple(_plank_from_plain(entry, f"{source}: planks[{i}]")
                           for i, entry in enumerate(planks)))


def _plank_from_plain(entry: object, where: str) -> Pose:
    if not isinstance(entry, dict):
        raise ValueError(f"{where}: expected an object with fields {', '.join(_PLANK_FIELDS)}")
    for key in entry:
        if key not in _PLANK_FIELDS:
            raise ValueError(f"{where}: unknown field {key!r} (known: {', '.join(_PLANK_FIELDS)})")
    xyz = _numbers(entry, "xyz", where)
    roll, pitch, yaw = (math.radians(v) for v in _numbers(entry, "rpy_deg", where))
    return Pose(xyz, quaternion_from_rpy(roll, pitch, yaw))  # type: ignore[arg-type]


def _numbers(entry: dict, key: str, where: str) -> tuple[float, float, float]:
    if key not in entry:
        raise ValueError(f"{where}: missing field {key!r}")
    values = entry[key]
    if not isinstance(values, list) or len(values) != 3:
        got = f"{len(values)}" if isinstance(values, list) else type(values).__name__
        raise ValueError(f"{where}.{key}: expected a list of 3 numbers, got {got}")
    for k, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(f"{where}.{key}[{k}]: expected a finite number, got {v!r}")
    return (float(values[0]), float(values[1]), float(values[2]))
