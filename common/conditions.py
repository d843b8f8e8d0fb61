"""Ground conditions over integer bit-set states.

A state is a Python ``int`` whose bit ``i`` is set when fluent atom ``i`` holds. A condition is
either a conjunction of literals (two masks, the common case and the fast one) or an and/or tree
of them. Constructors simplify as they go, so static or unreachable parts vanish at grounding.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable


@dataclass(frozen=True)
class Literals:
    """All atoms in ``pos`` hold and none in ``neg`` does."""

    pos: int
    neg: int

    def holds(self, state: int) -> bool:
        return state & self.pos == self.pos and not state & self.neg

    @property
    def atoms(self) -> int:
        return self.pos | self.neg


@dataclass(frozen=True)
class AllOf:
    """Every part holds (``literals`` merged into one mask pair, ``parts`` are disjunctions)."""

    literals: Literals
    parts: tuple["AnyOf", ...]

    def holds(self, state: int) -> bool:
        return self.literals.holds(state) and all(p.holds(state) for p in self.parts)

    @property
    def atoms(self) -> int:
        mask = self.literals.atoms
        for part in self.parts:
            mask |= part.atoms
        return mask


@dataclass(frozen=True)
class AnyOf:
    """At least one part holds; the empty disjunction is false."""

    parts: tuple["Condition", ...]

    def holds(self, state: int) -> bool:
        return any(p.holds(state) for p in self.parts)

    @property
    def atoms(self) -> int:
        mask = 0
        for part in self.parts:
            mask |= part.atoms
        return mask


Condition = Literals | AllOf | AnyOf
TRUE = Literals(0, 0)
FALSE = AnyOf(())


def is_true(condition: Condition) -> bool:
    return condition == TRUE


def is_false(condition: Condition) -> bool:
    return condition == FALSE


def all_of(conditions: Iterable[Condition]) -> Condition:
    """The simplified conjunction of ``conditions``."""
    pos = neg = 0
    parts: list[AnyOf] = []
    for c in conditions:
        if isinstance(c, Literals):
            pos, neg = pos | c.pos, neg | c.neg
        elif isinstance(c, AllOf):
            pos, neg = pos | c.literals.pos, neg | c.literals.neg
            parts.extend(c.parts)
        elif not c.parts:
            return FALSE
        else:
            parts.append(c)
        if pos & neg:
            return FALSE
    literals = Literals(pos, neg)
    if not parts:
        return literals
    return AllOf(literals, tuple(dict.fromkeys(parts)))


def any_of(conditions: Iterable[Condition]) -> Condition:
    """The simplified disjunction of ``conditions``."""
    parts: list[Condition] = []
    for c in conditions:
        if c == TRUE:
            return TRUE
        if isinstance(c, AnyOf):
            parts.extend(c.parts)
        else:
            parts.append(c)
    parts = list(dict.fromkeys(parts))
    if len(parts) == 1:
        return parts[0]
    return AnyOf(tuple(parts))


def relaxed_positive(condition: Condition) -> int:
    """Atoms that must hold for ``condition`` to hold (a delete relaxation ignores the rest)."""
    if isinstance(condition, Literals):
        return condition.pos
    if isinstance(condition, AllOf):
        return condition.literals.pos
    return 0
