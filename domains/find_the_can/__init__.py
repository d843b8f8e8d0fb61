"""find-the-can: a Panda opens drawers to find a can, then picks it (the paper's problem 5).

The can is in the upper drawer with probability ``p_upper`` (0.6 by default) and in the lower one
otherwise; the robot does not know which until it opens a drawer. The goal is holding the can.

- :mod:`domains.find_the_can.model`: the abstract side (PPDDL, named outcomes, generator domain
  sizes, goal, :func:`~domains.find_the_can.model.build_instance`);
- :mod:`domains.find_the_can.scene`: the world as plain data (cabinet, drawers, hidden can);
- :mod:`domains.find_the_can.refiners`: the geometric side (PyBullet/OMPL), loaded by workers only
  through the ``stamp.refiners`` entry point.

This module and the two abstract ones never import PyBullet or OMPL: the coordinator imports
them.
"""

from __future__ import annotations

from common.problem import Domain
from domains.find_the_can.model import DOMAIN_NAME, PARAMETERS, PROBLEMS, build_instance

DOMAIN = Domain(
    name=DOMAIN_NAME,
    description="a Panda opens the drawers of a cabinet to find a can (upper drawer with "
    "probability p_upper, else lower), then picks it",
    parameters=PARAMETERS,
    problems=PROBLEMS,
    build_instance=build_instance,
)

__all__ = ["DOMAIN"]
