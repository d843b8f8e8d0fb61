"""The cluttered-table refiners (the geometric side; loaded by workers only).

``make_refiners(world, params)`` is registered in the ``stamp.refiners`` group as
``cluttered_table``. It is the toolkit's pick and place (``workers.manip.pick_place``) with two
hooks filled in:

- ``grasps``: a pick of the target along one of its sector trajectories
  (``domains.cluttered_table.model``) tries top grasps only, whose fingers close along a heading
  in that trajectory's sector (:func:`sector_grasps`); every other pick tries the default grasps.
  IK, motion planning, collision checks and obstruction facts are the same for all;
- ``placements``: ``pose_side`` is the side area, ``pose_bin`` the bin, through
  ``PickPlaceParams.pose_regions``; with slots, the free slots come first (below).

The outcomes (names, probabilities, this domain's abstract effects) come with each job step, as
the coordinator's abstract model has them.

**Slots** (the clear task): when ``params["slots"]`` lists can centres for a pose symbol, a place
at that pose tries the free slots in their order, :data:`SLOT_CANDIDATES` placements each
(``workers.manip.placements.slot_placements``: the centre within :data:`SLOT_JITTER`, a random
yaw that turns the fingers, so a candidate whose fingers hit a neighbour is followed by one that
misses it), then free poses anywhere in the pose's region.
A slot is free when no can's centre is within :data:`SLOT_FREE_DISTANCE` of it, so an occupied
slot is never tried (and never names its occupant as an obstruction). Packed slots are what let
the bin take eight cans (corners, then edges, the middle kept free for the fingers: see
``layout.BIN_SLOTS``); random free poses jam it after four or five.

``params`` is ``PickPlaceParams.to_plain()`` plus ``"sectors"``: ``{trajectory: [low, high]}``,
the heading range (degrees, modulo 180) each pick trajectory of the target stands for
(:attr:`~domains.cluttered_table.model.Model.sectors`), and optionally ``"slots"``:
``{pose symbol: [[x, y], ...]}``.
"""

from __future__ import annotations

import itertools
import math
import random
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

from common.concrete_state import ConcreteState, Pose
from common.pick_place import CAN_RADIUS, PICK, PLACE, PickPlaceParams
from common.refinement import ActionRef
from common.scene import Cylinder, Shape
from workers.manip import pick_place as pp
from workers.manip.grasps import GraspSample, default_grasps, top_grasp
from workers.manip.placements import region_placements, slot_placements
from workers.refiner import ActionRefiner
from workers.world import World

SECTOR_STRATA = 4
"""The first grasps of a sector pick are one per equal slice of the sector (jittered), then the
headings are uniform in the sector."""
SLOT_JITTER = 0.001
"""Metres a can's centre may be off its slot's (in x and in y)."""
SLOT_CANDIDATES = 4
"""Candidates drawn from one free slot before the next free slot is tried. A candidate's yaw is
random (``slot_placements`` draws it), and a can at an edge slot of a filling bin fits only
for finger lines within about 20 degrees of the axis through the middle
(``layout.BIN_SLOTS``). Measured on clear-delicate-8 seed 1, where every grasp crushes its can:
3 of 30 candidates at an edge fit for the seventh and eighth cans, about half for the fifth.
Refining that path from the root (layout seeds 1-3, job seeds 0-3, the eight slots): with 2
candidates, 12 of 12 tries took 0.7-8.2 s, and in 8 a can fell back to a free pose. With 4,
they took 0.7-2.2 s and every can was at a slot. The job's budget is 8 candidates an action.

The limit: a job whose first step is the place of a seventh or eighth crushed can cannot
backtrack into a new grasp. Its 8 random yaws then all miss with probability about 0.3, and
the refiner's obstruction facts make that branch a dead end. At p = 0.9 the p/c order refines
those places inside longer jobs, and clear-delicate-7 and -8 are covered in full (seeds 1-5).
At p = 0.5 such jobs do come: clear-delicate-7-p0.5 lost 1-2 of 128 paths in 2 of seeds 1-5,
and -8-p0.5 lost 1-4 of 256 in 3. Choosing the yaw (the ``placements`` hook could) would fix
it: yaws with the finger line within 15 degrees of the slot's open axis (a measurement-only
patch) fit in 26-27 of 30 candidates, against 4-5 of 30 for random yaws."""
SLOT_FREE_DISTANCE = 2 * CAN_RADIUS + 2 * SLOT_JITTER + 0.001
"""A slot is free when every free can's centre is at least this far from it (x-y)."""


def sector_grasps(can: Pose, cylinder: Cylinder, sector: tuple[float, float],
                  rng: random.Random) -> Iterator[GraspSample]:
    """Top grasps of a can whose fingers close along a heading in ``sector`` (degrees, modulo
    180), forever: one per slice of the sector first (:data:`SECTOR_STRATA`, shuffled), then
    uniform. Each grasp's wrist is turned by 0 or 180 degrees at random (the same finger line,
    a different arm configuration)."""
    lo, hi = sector
    width = (hi - lo) / SECTOR_STRATA
    first = [lo + (k + rng.random()) * width for k in range(SECTOR_STRATA)]
    rng.shuffle(first)
    count = 0
    while True:
        heading = first[count] if count < len(first) else rng.uniform(lo, hi)
        count += 1
        closing = math.radians(heading) + (math.pi if rng.random() < 0.5 else 0.0)
        # top_grasp's yaw is the heading of the gripper's x axis; its fingers close along y,
        # 90 degrees clockwise of x.
        yield top_grasp(can, cylinder, closing + math.pi / 2)


def make_refiners(world: World, params: Mapping[str, Any]) -> dict[str, ActionRefiner]:
    """The cluttered-table refiners for ``world`` (see the module docstring)."""
    sectors = {traj: (float(lo), float(hi)) for traj, (lo, hi) in params["sectors"].items()}
    opening = pp.gripper_opening(world)

    def grasps(action: ActionRef, can: Pose, shape: Shape, robot_xy: tuple[float, float],
               rng: random.Random) -> Iterator[GraspSample]:
        sector = sectors.get(PICK.bind(action)["traj"])
        if sector is None:
            return default_grasps(action, can, shape, robot_xy, rng, opening)
        return sector_grasps(can, shape, sector, rng)

    base = PickPlaceParams.from_plain(params)
    slots = {pose: tuple((float(x), float(y)) for x, y in xys)
             for pose, xys in params.get("slots", {}).items()}

    def placements(action: ActionRef, state: ConcreteState, shape: Shape,
                   rng: random.Random) -> Iterator[Pose]:
        pose = PLACE.bind(action)["pose"]
        region = base.region_for_pose(pose)
        at = slots.get(pose, ())
        free = [at[i] for i in free_slots(state, at)]
        return itertools.chain(
            slot_placements(free, region.z, shape, base.place_clearance, rng,
                            per_slot=SLOT_CANDIDATES, jitter=SLOT_JITTER),
            region_placements(region, shape, base.place_clearance, rng))

    return pp.make_refiners(world, params, grasps=grasps, placements=placements)


def free_slots(state: ConcreteState, slots: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the slots no free can stands on (see :data:`SLOT_FREE_DISTANCE`), in order."""
    centres = [pose.position[:2] for _, pose in state.objects]
    return [i for i, slot in enumerate(slots)
            if all(math.dist(slot, c) >= SLOT_FREE_DISTANCE for c in centres)]
