"""aircraft inspection: a UAV finds the faulty part of an aircraft in a hangar and tells the
supervisor (the paper's problem 2). Its flights and inspections may drift, its sensor may miss
the fault, and its battery, which only refinement can judge, sends it back to the dock.

- :mod:`domains.aircraft_inspection.model`: the abstract side (PPDDL, named outcomes, problems);
- :mod:`domains.aircraft_inspection.scene`: the hangar as plain data;
- :mod:`domains.aircraft_inspection.refiners`: the geometric side (PyBullet/OMPL), loaded by
  workers only through the ``stamp.refiners`` entry point.
"""

from __future__ import annotations

from common.problem import Domain
from domains.aircraft_inspection.model import DOMAIN_NAME, PARAMETERS, PROBLEMS, build_instance

DOMAIN = Domain(
    name=DOMAIN_NAME,
    description="a UAV with drifting flights, a sensor that misses with probability q and a "
    "battery finds the faulty part of an aircraft and notifies the supervisor",
    parameters=PARAMETERS,
    problems=PROBLEMS,
    build_instance=build_instance,
)

__all__ = ["DOMAIN"]
