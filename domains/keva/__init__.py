"""Keva structures: a Panda builds a structure of Keva planks (11.4 x 1.9 x 0.64 cm) from a
list of plank poses, picking each plank from whichever of two feeder spots a person put it at
(the paper's problem 3: 3pi, Tower-12, Twisted-Tower-12, and larger towers).

- :mod:`domains.keva.structure`: structures as data files (``structures/*.json``);
- :mod:`domains.keva.scene`: the workcell as plain data;
- :mod:`domains.keva.model`: the abstract side (PPDDL, named outcomes, problems);
- :mod:`domains.keva.refiners`: the geometric side, loaded by workers only through the
  ``stamp.refiners`` entry point.
"""

from __future__ import annotations

from common.problem import Domain
from domains.keva.model import DOMAIN_NAME, PARAMETERS, PROBLEMS, build_instance

DOMAIN = Domain(
    name=DOMAIN_NAME,
    description="a Panda builds a Keva-plank structure, each plank put down by a person at one "
    "of two feeder spots (0.8 / 0.2)",
    parameters=PARAMETERS,
    problems=PROBLEMS,
    build_instance=build_instance,
)

__all__ = ["DOMAIN"]
