"""What a STAMP problem is, as plain data both sides share: a domain's parameters and named
problems, the goal a leaf must meet, and the :class:`ProblemInstance` a domain builds.

A domain (one package under ``domains/`` or a third-party one) has two sides, kept apart so the
coordinator never loads PyBullet or OMPL:

- its **abstract side**, a :class:`Domain` (found through the ``stamp.domains`` entry points,
  ``domains.registry``): the parameters and named problems, and :meth:`Domain.build`, which
  turns parameters and a seed into a :class:`ProblemInstance`: the PPDDL abstract model, the
  scene, the start state, the goal, the abstract outcomes of each ground action (named as the
  refiners name them), the generator domain sizes for the p/c estimate, and which refiner
  library the workers use;
- its **geometric side**, a refiner library that only workers import (``workers.refiner``).

Contract between a domain's PPDDL and its refiners (the coordinator relies on it):

- every action schema of the PPDDL that a policy can use has a refiner of the same name, whose
  arguments are the PPDDL action's parameters in the same order;
- :attr:`ProblemInstance.outcomes` gives, for a ground action, the named outcomes with the same
  probabilities as the PPDDL outcome distribution of that action, and effects such that
  ``effect.apply(atoms)`` of a state's atoms is that PPDDL outcome's successor (deleting atoms
  that are not there is harmless, so an effect may list every atom the outcome may delete). The
  coordinator sends them with every step of a job; a refiner gives a concrete successor for
  each name;
- a refiner's failure facts are ground atoms of :attr:`ProblemInstance.open_predicates`, which
  the grounder keeps as fluents so the coordinator can add them to any abstract state.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from common.concrete_state import ConcreteState
from common.refinement import ActionRef, GroundOutcome
from common.scene import Scene


class DomainError(ValueError):
    """Bad domain name, problem name or parameter (the message names which and what is
    allowed); ``field`` is the parameter's name when one parameter is at fault."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


@dataclass(frozen=True)
class GoalCondition:
    """A geometric goal condition on a concrete state.

    - ``in_region``: free object ``object``'s position lies in the axis-aligned box
      ``[low, high]`` (world frame, metres);
    - ``held``: the robot holds ``object``;
    - ``hand_empty``: the robot holds nothing;
    - ``flag``: the state's flag ``name`` equals ``value``.
    """

    type: Literal["in_region", "held", "hand_empty", "flag"]
    object: str | None = None
    low: tuple[float, float, float] | None = None
    high: tuple[float, float, float] | None = None
    name: str | None = None
    value: Any = None

    @classmethod
    def near(cls, obj: str, position: Sequence[float], tolerance: float) -> GoalCondition:
        """``in_region``: ``obj``'s centre within ``tolerance`` of ``position`` in x, y and z."""
        return cls("in_region", object=obj, low=tuple(c - tolerance for c in position),
                   high=tuple(c + tolerance for c in position))

    def holds(self, state: ConcreteState) -> bool:
        """Whether ``state`` meets this condition."""
        if self.type == "in_region":
            try:
                pos = state.object_pose(str(self.object)).position
            except KeyError:
                return False
            assert self.low is not None and self.high is not None
            return all(lo <= v <= hi for v, lo, hi in zip(pos, self.low, self.high))
        if self.type == "held":
            return state.held is not None and state.held.name == self.object
        if self.type == "hand_empty":
            return state.held is None
        return state.flag(str(self.name)) == self.value

    def describe(self) -> str:
        """Human-readable form, for error messages."""
        if self.type == "in_region":
            return f"{self.object} in box {list(self.low or ())}..{list(self.high or ())}"
        if self.type == "held":
            return f"holding {self.object}"
        if self.type == "hand_empty":
            return "hand empty"
        return f"flag {self.name} == {self.value!r}"

    def to_plain(self) -> dict:
        data: dict[str, Any] = {"type": self.type}
        if self.type in ("in_region", "held"):
            data["object"] = self.object
        if self.type == "in_region":
            data["low"] = list(self.low or ())
            data["high"] = list(self.high or ())
        if self.type == "flag":
            data["name"] = self.name
            data["value"] = self.value
        return data


@dataclass(frozen=True)
class Goal:
    """What a leaf marked ``goal`` must satisfy: ``atoms`` (a conjunction of positive ground
    atoms, checked against the leaf's abstract atoms when the file gives them) and geometric
    ``conditions`` (checked against the leaf's concrete state)."""

    atoms: tuple[str, ...] = ()
    conditions: tuple[GoalCondition, ...] = ()

    def to_plain(self) -> dict:
        return {"atoms": list(self.atoms), "conditions": [c.to_plain() for c in self.conditions]}




_TYPE_WORDS = {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}


@dataclass(frozen=True)
class Parameter:
    """A problem parameter: its name, default (whose type is the parameter's type), what it
    means, the allowed values when they are few (empty: any value of the type), and bounds
    (``minimum``/``maximum`` inclusive, ``exclusive_minimum``/``exclusive_maximum`` strict; the
    names and meaning of JSON Schema's)."""

    name: str
    default: Any
    description: str
    choices: tuple[Any, ...] = ()
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: float | None = None
    exclusive_maximum: float | None = None

    @property
    def kind(self) -> type:
        """The parameter's type: ``bool``, ``int``, ``float`` or ``str``."""
        return type(self.default)

    def parse(self, text: str) -> Any:
        """The value of ``--set name=text``, converted to the parameter's type and checked."""
        kind = self.kind
        try:
            if kind is bool:
                if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError(text)
                value: Any = text.lower() in ("true", "1", "yes")
            else:
                value = kind(text)
        except ValueError:
            raise DomainError(
                f"parameter {self.name!r}: {text!r} is not {_TYPE_WORDS[kind]}", self.name
            ) from None
        return self.check(value)

    def coerce(self, value: Any) -> Any:
        """A JSON value as the parameter's type (an integer where a float is wanted becomes a
        float; nothing else is converted), checked; :class:`DomainError` naming the type."""
        kind = self.kind
        ok = (isinstance(value, bool) if kind is bool else
              isinstance(value, int) and not isinstance(value, bool) if kind is int else
              isinstance(value, int | float) and not isinstance(value, bool) if kind is float
              else isinstance(value, kind))
        if not ok:
            raise DomainError(
                f"parameter {self.name!r}: {value!r} is not {_TYPE_WORDS[kind]}", self.name)
        return self.check(kind(value))

    def check(self, value: Any) -> Any:
        """``value`` if it is allowed, else :class:`DomainError` naming the allowed values."""
        if self.choices and value not in self.choices:
            allowed = ", ".join(str(c) for c in self.choices)
            raise DomainError(f"parameter {self.name!r}: {value!r} is not one of {allowed}",
                              self.name)
        if isinstance(value, int | float) and not isinstance(value, bool):
            if isinstance(value, float) and not math.isfinite(value):
                raise DomainError(f"parameter {self.name!r}: {value!r} is not a finite number",
                                  self.name)
            low = self.minimum if self.exclusive_minimum is None else self.exclusive_minimum
            high = self.maximum if self.exclusive_maximum is None else self.exclusive_maximum
            if not ((self.minimum is None or value >= self.minimum)
                    and (self.maximum is None or value <= self.maximum)
                    and (self.exclusive_minimum is None or value > self.exclusive_minimum)
                    and (self.exclusive_maximum is None or value < self.exclusive_maximum)):
                raise DomainError(f"parameter {self.name!r}: {value!r} is not in "
                                  f"{self._interval(low, high)}", self.name)
        return value

    def _interval(self, low: float | None, high: float | None) -> str:
        """The allowed range in words: ``1..8`` (integers), ``(0, 1)``, ``[0, 0.05]``, ``at
        least 1``."""
        if low is not None and high is not None:
            if self.kind is int and self.exclusive_minimum is None and (
                    self.exclusive_maximum is None):
                return f"{low:g}..{high:g}"
            left = "(" if self.exclusive_minimum is not None else "["
            right = ")" if self.exclusive_maximum is not None else "]"
            return f"{left}{low:g}, {high:g}{right}"
        if low is not None:
            return f"{'more than' if self.exclusive_minimum is not None else 'at least'} {low:g}"
        return f"{'less than' if self.exclusive_maximum is not None else 'at most'} {high:g}"

    def json_schema(self) -> dict[str, Any]:
        """The parameter as a JSON Schema (what ``GET /v1/domains`` shows)."""
        names = {bool: "boolean", int: "integer", float: "number", str: "string"}
        schema: dict[str, Any] = {"type": names.get(self.kind, "string"),
                                  "default": self.default, "description": self.description}
        if self.choices:
            schema["enum"] = list(self.choices)
        for key in ("minimum", "maximum", "exclusive_minimum", "exclusive_maximum"):
            bound = getattr(self, key)
            if bound is not None:
                camel = key.split("_")[0] + "".join(w.title() for w in key.split("_")[1:])
                schema[camel] = bound
        return schema


@dataclass(frozen=True)
class NamedProblem:
    """A named instance: parameter values over the domain's defaults, and what it is."""

    name: str
    params: Mapping[str, Any]
    description: str = ""


@dataclass(frozen=True)
class ProblemInstance:
    """One concrete problem, everything the coordinator needs to solve it (plain data and pure
    functions: no PyBullet).

    - ``key``: stable identity of the problem (domain, problem, parameters, seed);
    - ``domain_pddl`` / ``problem_pddl``: the abstract model, PPDDL text;
    - ``open_predicates``: predicates whose atoms refinement may report as failure facts;
    - ``scene`` / ``start``: the concrete world and its initial state;
    - ``refiners`` / ``refiner_params``: the refiner library workers load (``stamp.refiners``
      name) and its plain-data parameters;
    - ``outcomes``: the named outcomes of a ground action (see the module docstring);
    - ``domain_sizes``: generator domain size per schema (refinement cost ``c`` of the p/c order);
    - ``goal``: what a goal leaf's concrete state must satisfy (written to the policy file);
    - ``horizon``: the initial abstract horizon (``None``: unbounded).
    """

    domain: str
    name: str
    key: str
    domain_pddl: str
    problem_pddl: str
    scene: Scene
    start: ConcreteState
    refiners: str
    refiner_params: Mapping[str, Any]
    outcomes: Callable[[ActionRef], tuple[GroundOutcome, ...]]
    domain_sizes: Mapping[str, int]
    goal: Goal
    open_predicates: tuple[str, ...] = ()
    horizon: int | None = None
    params: Mapping[str, Any] = field(default_factory=dict)


BuildFn = Callable[[Mapping[str, Any], int], ProblemInstance]
"""``build(params, seed)``: the instance for complete, checked parameters and a layout seed."""


@dataclass(frozen=True)
class Domain:
    """A domain's abstract side (see the module docstring)."""

    name: str
    description: str
    parameters: tuple[Parameter, ...]
    problems: tuple[NamedProblem, ...]
    build_instance: BuildFn

    def parameter(self, name: str) -> Parameter:
        for p in self.parameters:
            if p.name == name:
                return p
        known = ", ".join(p.name for p in self.parameters) or "none"
        raise DomainError(f"domain {self.name!r} has no parameter {name!r} (parameters: {known})",
                          name)

    def problem(self, name: str) -> NamedProblem:
        for p in self.problems:
            if p.name == name:
                return p
        known = ", ".join(p.name for p in self.problems)
        raise DomainError(f"domain {self.name!r} has no problem {name!r} (problems: {known})")

    def resolve_params(
        self, problem: str | None = None, overrides: Mapping[str, str] | None = None,
        values: Mapping[str, Any] | None = None,
    ) -> tuple[str, dict[str, Any]]:
        """The problem's name and complete parameters: defaults, then the named problem's values,
        then ``overrides`` (text, as ``--set`` gives them), then ``values`` (typed, as a JSON
        body gives them)."""
        named = self.problem(problem) if problem else self.problems[0]
        params = {p.name: p.default for p in self.parameters}
        for key, value in named.params.items():
            params[key] = self.parameter(key).check(value)
        for key, text in (overrides or {}).items():
            params[key] = self.parameter(key).parse(text)
        for key, value in (values or {}).items():
            params[key] = self.parameter(key).coerce(value)
        return named.name, params

    def build(
        self,
        problem: str | None = None,
        overrides: Mapping[str, str] | None = None,
        seed: int = 0,
        *,
        values: Mapping[str, Any] | None = None,
    ) -> ProblemInstance:
        """The instance of a named problem (default: the first) with ``overrides`` (text) or
        ``values`` (typed) and ``seed``."""
        name, params = self.resolve_params(problem, overrides, values)
        instance = self.build_instance(params, seed)
        if instance.name != name:
            instance = replace(instance, name=name)
        return instance

    def to_plain(self) -> dict:
        """What ``stamp domains --json`` and ``GET /v1/domains`` show."""
        return {
            "name": self.name,
            "description": self.description,
            "parameters": [
                {"name": p.name, "default": p.default, "description": p.description,
                 "choices": list(p.choices), "schema": p.json_schema()}
                for p in self.parameters
            ],
            "problems": [
                {"name": p.name, "params": dict(p.params), "description": p.description}
                for p in self.problems
            ],
        }


def matching_problem(params: Mapping[str, Any], parameters: Sequence[Parameter],
                     problems: Sequence[NamedProblem]) -> str | None:
    """The first named problem whose parameters (over the defaults) are exactly ``params``, or
    ``None``: what a domain calls an instance built from ``params``."""
    defaults = {p.name: p.default for p in parameters}
    for problem in problems:
        if {**defaults, **problem.params} == dict(params):
            return problem.name
    return None


def problem_key(domain: str, name: str, params: Mapping[str, Any], seed: int) -> str:
    """A stable key for (domain, problem, parameters, seed): equal inputs give equal keys in any
    process."""
    text = json.dumps([domain, name, dict(sorted(params.items())), seed], sort_keys=True,
                      default=str)
    return f"{domain}/{name}/{hashlib.sha256(text.encode()).hexdigest()[:16]}"


def parse_overrides(pairs: Sequence[str]) -> dict[str, str]:
    """``["n_cans=20", "p=0.5"]`` as a dict; :class:`DomainError` on an item without ``=``."""
    out: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise DomainError(f"--set {pair!r}: expected KEY=VALUE")
        out[key.strip()] = value.strip()
    return out
