"""The ground actions of a task: one schema bound to objects each, and the families of actions
that differ only in effect-only parameters, made on first use (see :mod:`common.grounding`)."""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from common import conditions as c
from common.ppddl import model as m

AtomKey = tuple[str, tuple[str, ...]]


class GroundingError(ValueError):
    """A request names an atom or action the grounded task does not have."""


@dataclass(frozen=True)
class GroundAction:
    """An action schema with its parameters bound to objects."""

    index: int
    schema: str
    args: tuple[str, ...]
    precondition: c.Condition

    @property
    def name(self) -> str:
        """``(schema arg1 ... argn)``, the PDDL spelling of the ground action."""
        return "(" + " ".join((self.schema, *self.args)) + ")"


@dataclass(frozen=True)
class Transition:
    """What applying an action in a state does: its expected cost and the successor distribution."""

    action: int
    cost: float
    successors: tuple[tuple[float, int], ...]  # (probability, successor state), successors distinct


def atom_name(key: AtomKey) -> str:
    return "(" + " ".join((key[0], *key[1])) + ")"


@dataclass(frozen=True, eq=False)
class FreeSchema:
    """An action schema with effect-only parameters (``free``), each ranging over ``domains``."""

    action: m.Action
    free: tuple[str, ...]  # in parameter order
    domains: tuple[tuple[str, ...], ...]

    @property
    def size(self) -> int:
        """The number of choices: ground actions per family."""
        return math.prod(len(d) for d in self.domains)

    @property
    def free_domains(self) -> dict[str, tuple[str, ...]]:
        return dict(zip(self.free, self.domains))

    def choice(self, offset: int) -> tuple[str, ...]:
        """The values of the free parameters of a family's ``offset``-th action (last one fastest)."""
        values = []
        for domain in reversed(self.domains):
            offset, i = divmod(offset, len(domain))
            values.append(domain[i])
        return tuple(reversed(values))

    def offset(self, values: tuple[str, ...]) -> int | None:
        """The inverse of ``choice``; None when a value is not in its parameter's domain."""
        offset = 0
        for domain, value in zip(self.domains, values):
            try:
                offset = offset * len(domain) + domain.index(value)
            except ValueError:
                return None
        return offset


@dataclass(frozen=True, eq=False)
class Family:
    """The ground actions of a ``FreeSchema`` for one binding of its other parameters.

    They are the indices ``start`` to ``start + schema.size - 1``, one per choice of the free
    parameters (``schema.choice``), and all have ``precondition``.
    """

    schema: FreeSchema
    binding: dict[str, str]  # the parameters other than the free ones
    precondition: c.Condition
    start: int

    @property
    def stop(self) -> int:
        return self.start + self.schema.size

    def binding_with(self, values: tuple[str, ...]) -> dict[str, str]:
        """The binding of every parameter for the choice ``values`` of the free ones."""
        binding = dict(self.binding)
        binding.update(zip(self.schema.free, values))
        return binding

    def args(self, values: tuple[str, ...]) -> tuple[str, ...]:
        binding = self.binding_with(values)
        return tuple(binding[p.name] for p in self.schema.action.parameters)

    def bound_args(self) -> tuple[str, ...]:
        """The values of the parameters other than the free ones, in parameter order."""
        return tuple(self.binding[p.name] for p in self.schema.action.parameters if p.name in self.binding)


class GroundActions(Sequence[GroundAction]):
    """A task's ground actions by index: first the eagerly grounded ones (``eager``), then the
    block of each family in order. A family's action is made on first access and kept; iterating
    makes every one (13 million on rectangle-tireworld p15), so iterate ``eager`` and ``families``
    instead where that matters."""

    def __init__(self, eager: tuple[GroundAction, ...], families: tuple[Family, ...] = ()) -> None:
        self.eager = eager
        self.families = families
        self._starts = [f.start for f in families]
        self._len = families[-1].stop if families else len(eager)
        self._made: dict[int, GroundAction] = {}
        self._lookup: dict[tuple[str, tuple[str, ...]], Family] | None = None
        self._schemas: dict[str, FreeSchema] = {}

    def __len__(self) -> int:
        return self._len

    def __getitem__(self, index):  # an int or a slice, like a tuple
        if isinstance(index, slice):
            return tuple(self[i] for i in range(*index.indices(self._len)))
        if index < 0:
            index += self._len
        if 0 <= index < len(self.eager):
            return self.eager[index]
        action = self._made.get(index)
        if action is None:
            action = self._made[index] = self._make(index)
        return action

    def __iter__(self) -> Iterator[GroundAction]:
        yield from self.eager
        for index in range(len(self.eager), self._len):
            yield self._made.get(index) or self._make(index)

    def _make(self, index: int) -> GroundAction:
        family, values = self.member(index)
        return GroundAction(index, family.schema.action.name, family.args(values), family.precondition)

    def member(self, index: int) -> tuple[Family, tuple[str, ...]]:
        """The family of a lazily grounded action and its choice of the free parameters."""
        if not len(self.eager) <= index < self._len:
            raise IndexError(f"ground action index {index} out of range")
        family = self.families[bisect_right(self._starts, index) - 1]
        return family, family.schema.choice(index - family.start)

    def find(self, schema: str, args: tuple[str, ...]) -> int | None:
        """The index of the family action ``(schema *args)``, or None when there is none."""
        if self._lookup is None:
            self._lookup = {(f.schema.action.name, f.bound_args()): f for f in self.families}
            self._schemas = {f.schema.action.name: f.schema for f in self.families}
        free_schema = self._schemas.get(schema)
        if free_schema is None or len(args) != len(free_schema.action.parameters):
            return None
        named = dict(zip((p.name for p in free_schema.action.parameters), args))
        family = self._lookup.get((schema, tuple(v for p, v in named.items() if p not in free_schema.free)))
        if family is None:
            return None
        offset = free_schema.offset(tuple(named[p] for p in free_schema.free))
        return None if offset is None else family.start + offset


def parse_atom(text: str) -> AtomKey:
    """``"(at a b)"`` → ``("at", ("a", "b"))`` (case-insensitive, like PDDL)."""
    parts = text.strip().strip("()").lower().split()
    if not parts:
        raise GroundingError(f"not an atom: {text!r}")
    return parts[0], tuple(parts[1:])
