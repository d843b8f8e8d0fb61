"""Random table layouts of the cluttered-table domain, as plain data (no PyBullet).

A layout (:func:`generate_layout`) is fixed by ``(n_cans, delicate_fraction, seed)``: the same
inputs give the same layout in any process (one ``random.Random(seed)`` drives every draw).

Where things are (metres, world frame; the Panda's base at the origin facing +x, the table top at
z = 0, see :func:`common.pick_place.pick_place_scene`):

- the **target** can stands in the robot's comfortable reach (centre 0.50-0.60 m from the base,
  heading within 25 degrees of straight ahead, ``|y| <= 0.18``);
- it is **boxed in** by :data:`NEIGHBOURS` neighbours, spaced 120 degrees around it (jittered by
  up to :data:`NEIGHBOUR_JITTER`), each a gap of :data:`CLUSTER_GAP` from it. Measured with the
  real refiners: the open Panda fingers (8 cm apart, each about 1.5 cm thick) then hit one or two
  neighbours whatever the heading of a top grasp, and side grasps hit them too, so the target's
  pick is obstructed; every heading is blocked by only one or two of the three, so moving one
  or two of them frees a grasp;
- the **clutter** (the other cans) stands anywhere in :data:`CLUTTER_LOW` .. :data:`CLUTTER_HIGH`
  outside the bin's keep-out box, at least :data:`CLUTTER_GAP` apart, and keeps clear of the
  cluster (:data:`TARGET_CLEARANCE`, :data:`NEIGHBOUR_CLEARANCE`), so that the neighbours can be
  grasped from outside and the target's obstructions are the neighbours, not the clutter;
- the **side** area (:data:`SIDE_LOW` .. :data:`SIDE_HIGH`, on the table's left, empty at the
  start) is where moved cans go; the **bin** (``common.pick_place.BIN_CENTER``) takes crushed ones.

Delicate cans: ``round(delicate_fraction * (n_cans - 1))`` of the non-target cans (never the
target). Two of the target's neighbours are among them whenever there are at least two (one when
there is one; all three when the clutter cannot take the rest), the others are drawn from the
clutter. Freeing a grasp of the target means moving one or two neighbours, so with two delicate
ones there is a choice between clearing a heading blocked by delicate cans and one blocked by
the sturdy one (see the package docstring).


**Clear layouts** (:func:`generate_clear_layout`, fixed by ``(n_clear, n_cans, seed)``) have no
target: ``n_clear`` delicate cans ``delicate1`` .. ``delicateK`` must all be taken off the table,
so they stand where nothing is in their way: centres :data:`CLEAR_REACH` from the base, every
two cans at least :data:`CLEAR_SPACING` apart (the fingers of any top grasp clear the
neighbours), and all of them at least :data:`DROP_CLEARANCE` from the **drop zone**
(:data:`DROP_LOW` .. :data:`DROP_HIGH`): the bin and, beside it on the table, the clear side
area (:data:`CLEAR_SIDE_LOW` .. :data:`CLEAR_SIDE_HIGH`). The rest (``can1`` ..) are sturdy
clutter anywhere else on the table under the same spacing. Cans set down in the side area or
dropped in the bin go to fixed **slots** (:data:`CLEAR_SIDE_SLOTS`, nine; :data:`BIN_SLOTS`,
eight, see ``domains.cluttered_table.refiners``): the bin takes eight cans only when they are
packed (random free poses jam it after four or five), and only with its middle left empty for
the fingers. So there are at most :data:`MAX_CLEAR` = 8 cans to clear: on the branch where
every grasp crushes its can, all of them go to the bin. A box around the whole drop zone is
a goal condition that holds on every branch, wherever a can went.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from common.pick_place import BIN_CENTER, BIN_INNER_HALF, BIN_WALL, CAN_RADIUS

TARGET = "target"
"""Name of the can to pick (the goal is to hold it)."""
NEIGHBOURS = 3
"""Cans boxing the target in."""
CLUSTER_GAP = (0.003, 0.010)
"""Range of the gap (m) between the target's surface and a neighbour's."""
NEIGHBOUR_JITTER = math.radians(8.0)
"""Largest change of a neighbour's direction from the even 120-degree spacing."""
TARGET_DISTANCE = (0.50, 0.60)
"""Range of the target's distance from the robot's base (m)."""
TARGET_HEADING = math.radians(25.0)
"""Largest heading of the target from straight ahead."""
TARGET_MAX_Y = 0.18
"""Largest ``|y|`` of the target (keeps the cluster away from the bin and the side area)."""
CLUTTER_LOW = (0.33, -0.52)
CLUTTER_HIGH = (0.85, 0.28)
"""Bounds of the clutter cans' centres (x, y)."""
CLUTTER_GAP = 0.015
"""Smallest gap (m) between two cans' surfaces, apart from the cluster's own gaps."""
TARGET_CLEARANCE = 0.16
"""Smallest distance (m) from the target's centre to a clutter can's centre."""
NEIGHBOUR_CLEARANCE = 0.115
"""Smallest distance (m) from a neighbour's centre to a clutter can's centre (room for the
fingers of a grasp of the neighbour from outside)."""
BIN_KEEPOUT = 0.04
"""Clearance (m) between a can's surface and the bin's outer walls."""
SIDE_LOW = (0.28, 0.34)
SIDE_HIGH = (0.52, 0.54)
"""The side area (x, y bounds of the surface), where moved cans are set down; empty at start."""
MAX_DRAWS = 200_000
"""Clutter positions drawn before a layout is given up (never reached up to 30 cans)."""

MAX_CLEAR = 8
"""Most delicate cans of a clear layout: as many as the bin has slots (:data:`BIN_SLOTS`), since
they all go to the bin when every grasp crushes its can. The table is not the limit. Eight
cans to clear and two clutter cans fit at the spacing rules below for every seed from 1 to 50
(nine would too)."""
CLEAR_REACH = (0.42, 0.72)
"""Range of the distance (m) from the robot's base to a can to clear's centre."""
CLEAR_SPACING = 0.12
"""Smallest distance (m) between two cans' centres in a clear layout: 6 cm of table between
them, more than the open fingers of a top grasp reach past a can's surface (about 4 cm)."""
CLEAR_CLUTTER_LOW = (0.33, -0.52)
CLEAR_CLUTTER_HIGH = (0.85, 0.50)
"""Bounds of the clutter cans' centres (x, y) in a clear layout."""
CLEAR_CLUTTER_REACH = 0.85
"""Largest distance (m) from the base to a clutter can's centre in a clear layout."""
SLOT_SPACING = 0.065
"""Distance (m) between neighbouring slots of the bin (5 mm between two cans' surfaces)."""
BIN_SLOTS = tuple(
    (round(BIN_CENTER[0] + i * SLOT_SPACING, 4), round(BIN_CENTER[1] + j * SLOT_SPACING, 4))
    for i, j in ((-1, -1), (-1, 1), (1, -1), (1, 1), (-1, 0), (1, 0), (0, -1), (0, 1))
)
"""Can centres (x, y) in the bin a dropped can is put at, in the order they are tried: the four
corners, then the four edges. The middle of the 3 x 3 grid is not a slot, and that is why the
bin takes eight cans and not nine.

The reason is the fingers. A top grasp's open fingers reach about 2.5 cm past the held can's
surface, on both sides of the line they close along. Their tips are below the tops of the cans
around it, and slots are only 5 mm apart, so that line must run over empty floor or over a wall
on both sides (the fingertips pass above the bin's walls). A corner, placed first, has no
neighbour. An edge comes after the corners and has one on each side along the wall, so its
fingers must close across it: one over the wall, one over the middle. The middle is therefore
every edge can's way in, whichever edges are full, and must stay empty. A can in the middle
would close off the edges still empty. Measured on clear-delicate-8 seed 1 (every grasp
crushing its can): with four corners and two edges full, a can is set at a third edge for
finger lines within about 20 degrees of the axis through the middle, and for no other. With
the middle as a ninth slot, tried last, a can could land there after an edge had been skipped,
and the eighth can then had nowhere to go. That path's refinement from the root timed out in
1 of 12 tries (layout seeds 1-3, job seeds 0-3), and in 4 of the other 11 a can fell back to a
free pose off the slots."""
CLEAR_SIDE_SLOTS = tuple(
    (x, y) for x, y in ((0.42, -0.04), (0.42, -0.20), (0.58, -0.04), (0.58, -0.20),
                        (0.42, -0.12), (0.58, -0.12), (0.50, -0.04), (0.50, -0.20),
                        (0.50, -0.12))
)
"""Can centres (x, y) of the clear side area, 8 cm apart, in the order they are tried."""
CLEAR_SIDE_LOW = (0.38, -0.24)
CLEAR_SIDE_HIGH = (0.62, 0.0)
"""The clear side area (x, y bounds of the surface; its free poses, if every slot fails, have
their centres within 3.5 cm of these bounds), beside the bin's +y wall."""
DROP_LOW = (0.37, -0.46, 0.0)
DROP_HIGH = (0.63, 0.0, 0.15)
"""The drop zone: every can centre in the clear side area or in the bin lies in this box."""
DROP_CLEARANCE = 0.10
"""Smallest distance (m, in x-y) from a can's centre to the drop zone in a clear layout."""
LAYOUT_ATTEMPTS = 50
"""Fresh starts of a clear layout before it is given up (the draws of one start may jam)."""


class LayoutError(ValueError):
    """No layout with the requested number of cans fits on the table."""


@dataclass(frozen=True)
class Layout:
    """Where the cans stand and which are delicate.

    ``cans``: ``(name, x, y)`` of every can: for a pick layout (:func:`generate_layout`) the
    target first, then ``can1`` .. ``canN-1``; for a clear layout (:func:`generate_clear_layout`)
    ``delicate1`` .. ``delicateK``, then ``can1`` ..; ``neighbours``: the cans boxing the target
    in (none in a clear layout); ``delicate``: the cans a grasp may crush (sorted by name);
    ``target``: the can to pick, ``None`` in a clear layout.
    """

    cans: tuple[tuple[str, float, float], ...]
    neighbours: tuple[str, ...]
    delicate: tuple[str, ...]
    seed: int
    target: str | None = TARGET

    @property
    def names(self) -> tuple[str, ...]:
        """Every can's name, in the order of :attr:`cans`."""
        return tuple(name for name, _, _ in self.cans)

    def position(self, name: str) -> tuple[float, float]:
        for can, x, y in self.cans:
            if can == name:
                return x, y
        raise KeyError(name)


def _in_bin_keepout(x: float, y: float) -> bool:
    half = BIN_INNER_HALF + BIN_WALL[0] + CAN_RADIUS + BIN_KEEPOUT
    return abs(x - BIN_CENTER[0]) < half and abs(y - BIN_CENTER[1]) < half


def _target_and_neighbours(rng: random.Random) -> list[tuple[float, float]]:
    while True:
        distance = rng.uniform(*TARGET_DISTANCE)
        heading = rng.uniform(-TARGET_HEADING, TARGET_HEADING)
        tx, ty = distance * math.cos(heading), distance * math.sin(heading)
        if abs(ty) <= TARGET_MAX_Y:
            break
    first = rng.uniform(-math.pi, math.pi)
    spots = [(tx, ty)]
    for k in range(NEIGHBOURS):
        angle = first + k * 2 * math.pi / NEIGHBOURS + rng.uniform(-NEIGHBOUR_JITTER,
                                                                   NEIGHBOUR_JITTER)
        d = 2 * CAN_RADIUS + rng.uniform(*CLUSTER_GAP)
        spots.append((tx + d * math.cos(angle), ty + d * math.sin(angle)))
    return spots


def _clutter(rng: random.Random, cluster: list[tuple[float, float]], count: int
             ) -> list[tuple[float, float]]:
    target, neighbours = cluster[0], cluster[1:]
    spacing = 2 * CAN_RADIUS + CLUTTER_GAP
    placed: list[tuple[float, float]] = []
    for _ in range(MAX_DRAWS):
        if len(placed) == count:
            return placed
        x = rng.uniform(CLUTTER_LOW[0], CLUTTER_HIGH[0])
        y = rng.uniform(CLUTTER_LOW[1], CLUTTER_HIGH[1])
        if _in_bin_keepout(x, y):
            continue
        if math.dist((x, y), target) < TARGET_CLEARANCE:
            continue
        if any(math.dist((x, y), n) < NEIGHBOUR_CLEARANCE for n in neighbours):
            continue
        if any(math.dist((x, y), q) < spacing for q in placed):
            continue
        placed.append((x, y))
    if len(placed) == count:
        return placed
    raise LayoutError(f"only {len(placed) + len(cluster)} cans fit on the table, not "
                      f"{count + len(cluster)}")


def generate_layout(n_cans: int, delicate_fraction: float, seed: int) -> Layout:
    """The layout for ``n_cans`` cans (target included) and ``seed`` (see the module docstring).

    :class:`LayoutError` if ``n_cans`` is below ``NEIGHBOURS + 1`` or the cans do not fit.
    """
    if n_cans < NEIGHBOURS + 1:
        raise LayoutError(f"a layout needs at least {NEIGHBOURS + 1} cans, not {n_cans}")
    if not 0.0 <= delicate_fraction <= 1.0:
        raise LayoutError(f"the delicate fraction must be in [0, 1], not {delicate_fraction}")
    rng = random.Random(seed)
    cluster = _target_and_neighbours(rng)
    others = _clutter(rng, cluster, n_cans - len(cluster))
    # Can numbers in random order, so that the neighbours are not always can1..can3.
    numbers = list(range(1, n_cans))
    rng.shuffle(numbers)
    named = [(f"can{n}", x, y) for n, (x, y) in zip(numbers, cluster[1:] + others)]
    neighbours = [name for name, _, _ in named[:NEIGHBOURS]]
    clutter = [name for name, _, _ in named[NEIGHBOURS:]]
    k = round(delicate_fraction * (n_cans - 1))
    at_target = max(min(k, NEIGHBOURS - 1), k - len(clutter))
    delicate = rng.sample(neighbours, at_target) + rng.sample(clutter, k - at_target)
    cans = ((TARGET, *cluster[0]),) + tuple(sorted(named, key=lambda c: int(c[0][3:])))
    return Layout(
        cans=tuple((n, round(x, 4), round(y, 4)) for n, x, y in cans),
        neighbours=tuple(sorted(neighbours, key=lambda n: int(n[3:]))),
        delicate=tuple(sorted(delicate, key=lambda n: int(n[3:]))),
        seed=seed,
    )


def _drop_distance(x: float, y: float) -> float:
    dx = max(DROP_LOW[0] - x, 0.0, x - DROP_HIGH[0])
    dy = max(DROP_LOW[1] - y, 0.0, y - DROP_HIGH[1])
    return math.hypot(dx, dy)


def _scatter(rng: random.Random, count: int, placed: list[tuple[float, float]],
             low: tuple[float, float], high: tuple[float, float],
             reach: tuple[float, float]) -> list[tuple[float, float]] | None:
    """``count`` centres uniform in ``low`` .. ``high`` at a distance from the base in
    ``reach``, clear of the drop zone and :data:`CLEAR_SPACING` from ``placed`` and each other;
    ``None`` if the draws of one start run out."""
    found: list[tuple[float, float]] = []
    for _ in range(MAX_DRAWS // LAYOUT_ATTEMPTS):
        if len(found) == count:
            break
        x, y = rng.uniform(low[0], high[0]), rng.uniform(low[1], high[1])
        if not reach[0] <= math.hypot(x, y) <= reach[1]:
            continue
        if _drop_distance(x, y) < DROP_CLEARANCE or _in_bin_keepout(x, y):
            continue
        if any(math.dist((x, y), q) < CLEAR_SPACING for q in placed + found):
            continue
        found.append((x, y))
    return found if len(found) == count else None


def generate_clear_layout(n_clear: int, n_cans: int, seed: int) -> Layout:
    """The clear layout for ``n_clear`` delicate cans among ``n_cans`` and ``seed`` (see the
    module docstring): ``delicate1`` .. first, then the clutter ``can1`` ...

    :class:`LayoutError` if ``n_clear`` is not in 1..:data:`MAX_CLEAR`, ``n_cans`` is below it,
    or the cans do not fit.
    """
    if not 1 <= n_clear <= MAX_CLEAR:
        raise LayoutError(f"a clear layout has 1 to {MAX_CLEAR} delicate cans, not {n_clear}")
    if n_cans < n_clear:
        raise LayoutError(f"{n_cans} cans cannot include {n_clear} delicate ones")
    rng = random.Random(seed)
    for _ in range(LAYOUT_ATTEMPTS):
        field = _scatter(rng, n_clear, [], (CLUTTER_LOW[0], 0.0), CLEAR_CLUTTER_HIGH,
                         CLEAR_REACH)
        if field is None:
            continue
        clutter = _scatter(rng, n_cans - n_clear, field, CLEAR_CLUTTER_LOW, CLEAR_CLUTTER_HIGH,
                           (0.0, CLEAR_CLUTTER_REACH))
        if clutter is None:
            continue
        delicate = tuple(f"delicate{k}" for k in range(1, n_clear + 1))
        names = delicate + tuple(f"can{k}" for k in range(1, n_cans - n_clear + 1))
        return Layout(
            cans=tuple((n, round(x, 4), round(y, 4)) for n, (x, y) in zip(names, field + clutter)),
            neighbours=(),
            delicate=delicate,
            seed=seed,
            target=None,
        )
    raise LayoutError(f"{n_cans} cans ({n_clear} to clear) do not fit {CLEAR_SPACING} m apart")
