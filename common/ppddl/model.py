"""The lifted PPDDL model: domains, problems, formulas and effects as small frozen types.

Terms are strings: a variable starts with ``?``, anything else names an object or constant.
Probabilities are exact ``Fraction`` values, so ``2/5`` and ``0.4`` mean the same thing and sums can
be checked without rounding.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction

from common.ppddl.errors import SourceLocation

OBJECT_TYPE = "object"


# ----------------------------------------------------------------------------- formulas
@dataclass(frozen=True)
class Atom:
    """``(predicate t1 ... tn)``: true in a state when that ground atom is in it."""

    predicate: str
    args: tuple[str, ...]
    location: SourceLocation | None = field(default=None, compare=False)

    def __str__(self) -> str:
        return "(" + " ".join((self.predicate, *self.args)) + ")"


@dataclass(frozen=True)
class Equals:
    """``(= t1 t2)``: true when both terms denote the same object."""

    left: str
    right: str


@dataclass(frozen=True)
class Not:
    """Negation of a formula."""

    operand: "Formula"


@dataclass(frozen=True)
class And:
    """Conjunction; the empty conjunction is true."""

    operands: tuple["Formula", ...]


@dataclass(frozen=True)
class Or:
    """Disjunction; the empty disjunction is false."""

    operands: tuple["Formula", ...]


@dataclass(frozen=True)
class Imply:
    """``(imply a b)``, the same as ``(or (not a) b)``."""

    antecedent: "Formula"
    consequent: "Formula"


@dataclass(frozen=True)
class Exists:
    """``(exists (?v - t ...) f)``: f holds for some objects of the variables' types."""

    variables: tuple["TypedName", ...]
    body: "Formula"


@dataclass(frozen=True)
class Forall:
    """``(forall (?v - t ...) f)``: f holds for all objects of the variables' types."""

    variables: tuple["TypedName", ...]
    body: "Formula"


Formula = Atom | Equals | Not | And | Or | Imply | Exists | Forall
TRUE = And(())


# ----------------------------------------------------------------------------- effects
@dataclass(frozen=True)
class AddEffect:
    """Make an atom true."""

    atom: Atom


@dataclass(frozen=True)
class DeleteEffect:
    """Make an atom false (an add of the same atom in the same outcome wins)."""

    atom: Atom


@dataclass(frozen=True)
class NumericEffect:
    """``(increase (f) n)`` / ``(decrease (f) n)`` on a 0-ary function: ``total-cost`` or ``reward``.

    ``amount`` is signed: a decrease is stored as a negative increase.
    """

    function: str
    amount: Fraction


@dataclass(frozen=True)
class AndEffect:
    """All parts happen together; independent probabilistic parts combine as a product."""

    parts: tuple["Effect", ...]


@dataclass(frozen=True)
class WhenEffect:
    """The body happens when the condition holds in the state before the action."""

    condition: Formula
    body: "Effect"


@dataclass(frozen=True)
class ForallEffect:
    """The body happens for every binding of the variables."""

    variables: tuple["TypedName", ...]
    body: "Effect"


@dataclass(frozen=True)
class ProbabilisticEffect:
    """Exactly one branch happens with its probability; with ``1 - sum`` nothing happens."""

    branches: tuple[tuple[Fraction, "Effect"], ...]


Effect = AddEffect | DeleteEffect | NumericEffect | AndEffect | WhenEffect | ForallEffect | ProbabilisticEffect
NO_EFFECT = AndEffect(())


# ----------------------------------------------------------------------------- declarations
@dataclass(frozen=True)
class TypedName:
    """A variable or object with its type (``object`` when untyped)."""

    name: str
    type: str = OBJECT_TYPE


@dataclass(frozen=True)
class Predicate:
    """A predicate symbol with its typed parameters."""

    name: str
    parameters: tuple[TypedName, ...]

    @property
    def arity(self) -> int:
        return len(self.parameters)


@dataclass(frozen=True)
class Action:
    """A lifted action schema: parameters, precondition and (possibly probabilistic) effect."""

    name: str
    parameters: tuple[TypedName, ...]
    precondition: Formula
    effect: Effect
    location: SourceLocation | None = field(default=None, compare=False)


@dataclass(frozen=True)
class Domain:
    """A PPDDL domain. ``types`` maps each type to its parent (``object`` has none)."""

    name: str
    requirements: frozenset[str]
    types: dict[str, str | None]
    constants: tuple[TypedName, ...]
    predicates: dict[str, Predicate]
    functions: frozenset[str]
    actions: tuple[Action, ...]
    path: str = ""

    def is_subtype(self, sub: str, sup: str) -> bool:
        """Whether type ``sub`` is ``sup`` or a descendant of it."""
        current: str | None = sub
        while current is not None:
            if current == sup:
                return True
            current = self.types.get(current)
        return sup == OBJECT_TYPE


@dataclass(frozen=True)
class Problem:
    """A PPDDL problem: objects, initial atoms, goal, and the reward/metric declarations."""

    name: str
    domain_name: str
    objects: tuple[TypedName, ...]
    init: tuple[Atom, ...]
    goal: Formula
    goal_reward: Fraction | None = None
    metric: tuple[str, str] | None = None  # ("maximize"|"minimize", function)
    path: str = ""
