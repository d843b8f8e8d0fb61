"""What a user asks the service to solve, checked against the domain's own parameter schema.

A request is plain data (the JSON body of ``POST /v1/problems``, stored as submitted): the
domain, a named problem and/or parameter values, the seed, and how to solve it (time limit,
target coverage, order, cost, priority). :func:`instantiate` turns it into the problem instance
and solve options, or raises :class:`RequestError` naming the field at fault (``params.n_cans``).
The same function rebuilds the problems found unfinished after a restart.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from common.problem import DomainError, ProblemInstance
from coordinator.solve_types import SolveOptions
from domains.registry import get_domain


class RequestError(ValueError):
    """A request the domain or the solver refuses; ``field`` is the path of the field at fault
    (``("params", "n_cans")``)."""

    def __init__(self, field: tuple[str, ...], message: str) -> None:
        super().__init__(message)
        self.field = field


@dataclass(frozen=True)
class Solvable:
    """A checked request: the instance and how to solve it."""

    instance: ProblemInstance
    options: SolveOptions


def instantiate(request: dict[str, Any]) -> Solvable:
    """The instance and options of ``request`` (keys as in ``coordinator.api.schemas``);
    :class:`RequestError` naming the field when the domain, the problem, a parameter or an
    option is refused."""
    try:
        domain = get_domain(request["domain"])
    except DomainError as exc:
        raise RequestError(("domain",), str(exc)) from None
    name = request.get("problem")
    if name is not None:
        try:
            domain.problem(name)
        except DomainError as exc:
            raise RequestError(("problem",), str(exc)) from None
    try:
        instance = domain.build(name, seed=int(request.get("seed", 0)),
                                values=request.get("params") or {})
    except DomainError as exc:
        where = ("params",) if exc.field is None else ("params", exc.field)
        raise RequestError(where, str(exc)) from None
    options = {key: request[key] for key in ("time_limit", "target_coverage", "order", "cost",
                                            "priority") if request.get(key) is not None}
    try:
        return Solvable(instance, SolveOptions(seed=int(request.get("seed", 0)), **options))
    except ValueError as exc:
        raise RequestError((), str(exc)) from None
