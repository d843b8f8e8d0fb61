"""Setting a dining table: a Panda on a mobile base carries two plates and two glasses from a
kitchen counter to their place settings, one at a time in its hand or on a tray that drops what
is piled on it past two items (the paper's problem 4).

- :mod:`domains.dining_table.scene`: the counter, the table, the items, as plain data;
- :mod:`domains.dining_table.model`: the abstract side (PPDDL, named outcomes, problems);
- :mod:`domains.dining_table.refiners`: the geometric side, loaded by workers only.
"""

from __future__ import annotations

from common.problem import Domain
from domains.dining_table.model import DOMAIN_NAME, PARAMETERS, PROBLEMS, build_instance

DOMAIN = Domain(
    name=DOMAIN_NAME,
    description="a mobile Panda sets a dining table with two plates and two glasses, by hand "
    "or on a tray that drops what is piled past two items (0.2 each)",
    parameters=PARAMETERS,
    problems=PROBLEMS,
    build_instance=build_instance,
)

__all__ = ["DOMAIN"]
