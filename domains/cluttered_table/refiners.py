"""The cluttered-table refiners (the geometric side; loaded by workers only).

``make_refiners(world, params)`` is registered in the ``stamp.refiners`` group as
``cluttered_table``. It is ``workers.pick_place``'s pick and place with two hooks filled in:

- ``grasps``: a pick of the target along one of its sector trajectories
  (``domains.cluttered_table.model``) tries top grasps only, whose fingers close along a heading
  in that trajectory's sector (:func:`sector_grasps`); every other pick tries the default grasps.
  IK, motion planning, collision checks and obstruction facts are the same for all;
- ``outcomes``: every concretization carries this domain's abstract effects
  (:func:`.model.outcomes`) instead of ``common.pick_place``'s default ones, so a policy file
  records the PPDDL's changes. ``place``: ``pose_side`` is the side area, ``pose_bin`` the bin,
  through ``PickPlaceParams.pose_regions``.

``params`` is ``PickPlaceParams.to_plain()`` plus ``"model"``: the instance's
:class:`~domains.cluttered_table.model.Model` as plain data.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterator, Mapping
from functools import partial
from typing import Any

from common.concrete_state import Pose
from common.pick_place import PICK
from common.refinement import ActionRef
from common.scene import Cylinder
from domains.cluttered_table.model import Model, outcomes
from workers import pick_place as pp
from workers.refiner import ActionRefiner
from workers.world import World

SECTOR_STRATA = 4
"""The first grasps of a sector pick are one per equal slice of the sector (jittered), then the
headings are uniform in the sector."""


def sector_grasps(can: Pose, cylinder: Cylinder, sector: tuple[float, float],
                  rng: random.Random) -> Iterator[pp.GraspSample]:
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
        yield pp.top_grasp(can, cylinder, closing + math.pi / 2)


def make_refiners(world: World, params: Mapping[str, Any]) -> dict[str, ActionRefiner]:
    """The cluttered-table refiners for ``world`` (see the module docstring)."""
    model = Model.from_plain(params["model"])

    def grasps(action: ActionRef, can: Pose, cylinder: Cylinder, robot_xy: tuple[float, float],
               rng: random.Random) -> Iterator[pp.GraspSample]:
        sector = model.sector(PICK.bind(action)["traj"])
        if sector is None:
            return pp.default_grasps(action, can, cylinder, robot_xy, rng)
        return sector_grasps(can, cylinder, sector, rng)

    return pp.make_refiners(world, params, outcomes=partial(outcomes, model), grasps=grasps)
