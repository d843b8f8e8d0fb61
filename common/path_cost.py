"""The refinement-cost estimate ``c`` of an RTL path, the denominator of the p/c order.

Each unrefined action costs its schema's generator **domain size** (the paper's example: four
grasps times five trajectories, 20, for one pick); a :class:`CostModel` says how a path combines
its actions' costs:

- :data:`SUM` (the default): the sum. Refinement time grows with the number of actions, each
  action's backtracking with its own domain, so a path of twelve actions costs about twelve
  times one action. The paper: "we can approximate this cost depending on the number of
  actions in an RTL path and the size of the domains of the arguments of those actions".
- :data:`PRODUCT`: the product over the whole path, the size of the joint space a global
  backtracking search could exhaust (the paper's proof sketch, ``\\hat c``). It grows
  exponentially with length, so it ranks a one-action path of probability 0.007 above a
  five-action path of probability 0.06; measured on clear-delicate-6 it reaches 80% of the
  coverage later than the sum (``bench/solve.py``, order section).

Both are monotone (adding an action never makes a path cheaper), which the coordinator's
search for the best path relies on (``coordinator.plan_eval``).
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

from common.refinement import ActionRef


@dataclass(frozen=True)
class CostModel:
    """How a path's cost combines its actions' domain sizes.

    ``empty``: the cost of a path with no unrefined action; ``extend(size, rest)``: the cost of
    an action of domain size ``size`` followed by a path of cost ``rest``; ``factorises``: the
    best ``p / c`` path from a node continues with the best path from the chosen successor (true
    for the product: ``p / c`` is then a product of per-step factors), so one candidate per node
    is enough.
    """

    name: str
    empty: float
    extend: Callable[[float, float], float]
    factorises: bool

    def of(self, sizes: Iterable[float]) -> float:
        """The cost of a path whose unrefined actions have these domain sizes."""
        cost = self.empty
        for size in reversed(list(sizes)):
            cost = self.extend(size, cost)
        return cost


SUM = CostModel("sum", 0.0, operator.add, factorises=False)
PRODUCT = CostModel("product", 1.0, operator.mul, factorises=True)
COST_MODELS: Mapping[str, CostModel] = {m.name: m for m in (SUM, PRODUCT)}


def cost_model(name: str) -> CostModel:
    """The cost model called ``name`` (``ValueError`` naming the known ones otherwise)."""
    try:
        return COST_MODELS[name]
    except KeyError:
        raise ValueError(
            f"cost model must be one of {', '.join(COST_MODELS)}, not {name!r}"
        ) from None


def path_cost(actions: Iterable[ActionRef], domain_sizes: Mapping[str, int],
              model: CostModel = SUM) -> float:
    """The estimate ``c`` of a path's unrefined ``actions`` (schema -> domain size, e.g.
    ``common.pick_place.domain_size``; a schema not listed counts 1)."""
    return model.of(float(domain_sizes.get(a.schema, 1)) for a in actions)

