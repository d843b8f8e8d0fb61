"""The domain registry: what a STAMP domain provides, and how ``stamp`` finds the installed ones.

A domain (one package under ``domains/`` or a third-party one) has two sides, kept apart so the
coordinator never loads PyBullet or OMPL:

- its **abstract side**, a :class:`Domain` object registered in the ``stamp.domains`` entry-point
  group (``cluttered_table = "domains.cluttered_table:DOMAIN"``): the parameters and named
  problems, and :meth:`Domain.build`, which turns parameters and a seed into a
  :class:`ProblemInstance`: the PPDDL abstract model, the scene, the start state, the goal, the
  abstract outcomes of each ground action (named as the refiners name them), the generator domain
  sizes for the p/c estimate, and which refiner library the workers use;
- its **geometric side**, a refiner library (``factory(world, params) -> {schema: ActionRefiner}``,
  see ``workers.refiner``) registered in the ``stamp.refiners`` entry-point group; only workers
  import it.

Contract between a domain's PPDDL and its refiners (the coordinator relies on it):

- every action schema of the PPDDL that a policy can use has a refiner of the same name, whose
  arguments are the PPDDL action's parameters in the same order;
- :attr:`ProblemInstance.outcomes` gives, for a ground action, the refiners' named outcomes with
  the same probabilities as the PPDDL outcome distribution of that action, and effects such that
  ``effect.apply(atoms)`` of a state's atoms is that PPDDL outcome's successor (deleting atoms that
  are not there is harmless, so an effect may list every atom the outcome may delete);
- a refiner's failure facts are ground atoms of :attr:`ProblemInstance.open_predicates`, which
  the grounder keeps as fluents so the coordinator can add them to any abstract state.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any

from common.concrete_state import ConcreteState
from common.policy_file import Goal
from common.refinement import ActionRef, GroundOutcome
from common.scene import Scene

DOMAINS_GROUP = "stamp.domains"
"""Entry-point group of the abstract sides (:class:`Domain` objects)."""
REFINERS_GROUP = "stamp.refiners"
"""Entry-point group of the geometric sides (refiner factories, loaded by workers only)."""


class DomainError(ValueError):
    """Bad domain name, problem name or parameter (the message names which and what is allowed)."""


@dataclass(frozen=True)
class Parameter:
    """A problem parameter: its name, default (whose type is the parameter's type), what it means,
    and the allowed values when they are few (empty: any value of the type)."""

    name: str
    default: Any
    description: str
    choices: tuple[Any, ...] = ()

    def parse(self, text: str) -> Any:
        """The value of ``--set name=text``, converted to the parameter's type and checked."""
        kind = type(self.default)
        try:
            if kind is bool:
                if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError(text)
                value: Any = text.lower() in ("true", "1", "yes")
            else:
                value = kind(text)
        except ValueError:
            raise DomainError(
                f"parameter {self.name!r}: {text!r} is not a {kind.__name__}"
            ) from None
        return self.check(value)

    def check(self, value: Any) -> Any:
        """``value`` if it is allowed, else :class:`DomainError` naming the allowed values."""
        if self.choices and value not in self.choices:
            allowed = ", ".join(str(c) for c in self.choices)
            raise DomainError(f"parameter {self.name!r}: {value!r} is not one of {allowed}")
        return value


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

    - ``key``: stable identity of the problem (domain, problem, parameters, seed), the workers'
      world-cache key;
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
        raise DomainError(f"domain {self.name!r} has no parameter {name!r} (parameters: {known})")

    def problem(self, name: str) -> NamedProblem:
        for p in self.problems:
            if p.name == name:
                return p
        known = ", ".join(p.name for p in self.problems)
        raise DomainError(f"domain {self.name!r} has no problem {name!r} (problems: {known})")

    def resolve_params(
        self, problem: str | None = None, overrides: Mapping[str, str] | None = None
    ) -> tuple[str, dict[str, Any]]:
        """The problem's name and complete parameters: defaults, then the named problem's values,
        then ``overrides`` (text, as ``--set`` gives them)."""
        named = self.problem(problem) if problem else self.problems[0]
        params = {p.name: p.default for p in self.parameters}
        for key, value in named.params.items():
            params[key] = self.parameter(key).check(value)
        for key, text in (overrides or {}).items():
            params[key] = self.parameter(key).parse(text)
        return named.name, params

    def build(
        self,
        problem: str | None = None,
        overrides: Mapping[str, str] | None = None,
        seed: int = 0,
    ) -> ProblemInstance:
        """The instance of a named problem (default: the first) with ``overrides`` and ``seed``."""
        name, params = self.resolve_params(problem, overrides)
        instance = self.build_instance(params, seed)
        if instance.name != name:
            instance = _renamed(instance, name)
        return instance

    def to_plain(self) -> dict:
        """What ``stamp domains --json`` and ``GET /v1/domains`` show."""
        return {
            "name": self.name,
            "description": self.description,
            "parameters": [
                {"name": p.name, "default": p.default, "description": p.description,
                 "choices": list(p.choices)}
                for p in self.parameters
            ],
            "problems": [
                {"name": p.name, "params": dict(p.params), "description": p.description}
                for p in self.problems
            ],
        }


def _renamed(instance: ProblemInstance, name: str) -> ProblemInstance:
    from dataclasses import replace

    return replace(instance, name=name)


def problem_key(domain: str, name: str, params: Mapping[str, Any], seed: int) -> str:
    """A stable key for (domain, problem, parameters, seed): equal inputs give equal keys in any
    process (the workers cache worlds by it)."""
    text = json.dumps([domain, name, dict(sorted(params.items())), seed], sort_keys=True,
                      default=str)
    return f"{domain}/{name}/{hashlib.sha256(text.encode()).hexdigest()[:16]}"


def installed_domains() -> dict[str, Domain]:
    """The domains registered in the ``stamp.domains`` entry-point group, by name."""
    found: dict[str, Domain] = {}
    for ep in entry_points(group=DOMAINS_GROUP):
        domain = ep.load()
        if not isinstance(domain, Domain):
            raise DomainError(f"entry point {ep.name!r} ({ep.value}) is not a stamp Domain")
        found[domain.name] = domain
    return dict(sorted(found.items()))


def get_domain(name: str) -> Domain:
    """The installed domain ``name``; :class:`DomainError` naming the installed ones if none.
    Only that entry point is loaded, so a broken third-party domain breaks only itself."""
    for ep in entry_points(group=DOMAINS_GROUP, name=name):
        domain = ep.load()
        if not isinstance(domain, Domain) or domain.name != name:
            raise DomainError(f"entry point {name!r} ({ep.value}) is not the stamp Domain {name!r}")
        return domain
    known = ", ".join(sorted(ep.name for ep in entry_points(group=DOMAINS_GROUP)))
    raise DomainError(f"unknown domain {name!r} (domains: {known or 'none installed'})")


def parse_overrides(pairs: Sequence[str]) -> dict[str, str]:
    """``["n_cans=20", "p=0.5"]`` as a dict; :class:`DomainError` on an item without ``=``."""
    out: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise DomainError(f"--set {pair!r}: expected KEY=VALUE")
        out[key.strip()] = value.strip()
    return out
