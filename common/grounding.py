"""Grounding: the lifted PPDDL model compiled into a task the SSP solver can run fast on.

Fluent atoms get integer indices and a state is an ``int`` bit set. Static predicates (never
changed by an action) are evaluated away at grounding; relaxed reachability from the initial state
(every outcome's adds, deletes ignored) prunes actions that can never be applied and atoms that can
never become true. Effects are compiled lazily, on the first request for an action's outcomes,
since some IPPC actions quantify over thousands of objects that a solve never touches.

*Effect-only parameters* are expanded lazily too. A parameter that occurs in the effect's atoms
only (not in the precondition, not in a ``when`` condition) picks what the action does without
changing where it applies: rectangle-tireworld's ``(ghostTeleport ?x ?y ?x2 ?y2)`` teleports a dead
robot from its cell to any of the n^2 cells, n^4 ground actions in all (13 million on p15). Such a
schema is grounded over its other parameters into *families*. A family's ground actions, one per
choice of the effect-only parameters, have their indices from the start (one block per family,
after the eagerly grounded actions), so ``len(task.actions)`` counts every ground action; an action
object and its effect are made on first use. Under the delete relaxation a family is one action
whose adds are the union over its choices (``GroundTask.relaxed_actions``), which is exact for
relaxed reachability and h-max: all choices share the precondition and the cost.

``open_predicates`` names predicates whose atoms may be asserted from outside after grounding (the
coordinator adds failure facts such as ``(obstructs traj can)`` and replans): their atoms are kept
as fluents even when no action adds them.
"""

from __future__ import annotations

import gc
import itertools
import math
from bisect import bisect_right
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from operator import itemgetter

from common import conditions as c
from common.bitset import bits
from common.effects import (
    NOTHING,
    Change,
    GroundAnd,
    GroundEffect,
    GroundProbabilistic,
    GroundWhen,
    Outcome,
    condition_atoms,
    outcome_distribution,
)
from common.ppddl import model as m
from common.ppddl.parser import ParsedFiles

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


@dataclass
class GroundTask:
    """A grounded PPDDL problem over bit-set states.

    ``uses_costs`` is true when the domain states action costs with ``(increase (total-cost) N)``;
    otherwise every action costs 1. ``actions`` holds every ground action, by index; the members of
    families (effect-only parameters, see the module docstring) are made on first use.
    """

    domain: m.Domain
    problem: m.Problem
    atoms: tuple[AtomKey, ...]
    atom_index: dict[AtomKey, int]
    init: int
    goal: c.Condition
    actions: GroundActions
    uses_costs: bool
    _bindings: list[tuple[m.Action, dict[str, str]]] = field(repr=False)  # of the eager actions
    _ctx: _Context = field(repr=False)
    _effects: dict[int, GroundEffect] = field(default_factory=dict, repr=False)
    _static_outcomes: dict[int, list[Outcome]] = field(default_factory=dict, repr=False)
    _condition_masks: dict[int, int] = field(default_factory=dict, repr=False)
    _outcome_cache: dict[tuple[int, int], list[Outcome]] = field(default_factory=dict, repr=False)
    _union_effects: dict[int, GroundEffect] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.actions, GroundActions):
            self.actions = GroundActions(tuple(self.actions))
        by_arity: dict[int, int] = {}
        for i, key in enumerate(self.atoms):
            by_arity[len(key[1])] = by_arity.get(len(key[1]), 0) | 1 << i
        self._arity_masks = [mask for _, mask in sorted(by_arity.items(), reverse=True)]
        self._anchored: dict[int, list[tuple[int, int, int]]] = {}
        self._unanchored: list[GroundAction] = []
        self._anchor_mask = 0
        for action in self.actions.eager:
            pre = action.precondition
            if isinstance(pre, c.Literals) and pre.pos:
                anchor = self._anchor(pre.pos)
                self._anchored.setdefault(anchor, []).append((pre.pos, pre.neg, action.index))
                self._anchor_mask |= 1 << anchor
            else:
                self._unanchored.append(action)
        # Families, indexed the same way: (pos, neg, first index, index after the last).
        self._family_anchored: dict[int, list[tuple[int, int, int, int]]] = {}
        self._family_unanchored: list[tuple[c.Condition, int, int]] = []
        self._family_anchor_mask = 0
        for family in self.actions.families:
            pre = family.precondition
            if isinstance(pre, c.Literals) and pre.pos:
                anchor = self._anchor(pre.pos)
                self._family_anchored.setdefault(anchor, []).append((pre.pos, pre.neg, family.start, family.stop))
                self._family_anchor_mask |= 1 << anchor
            else:
                self._family_unanchored.append((pre, family.start, family.stop))

    def _anchor(self, pos: int) -> int:
        """The precondition atom to index an action by: the first one of the highest arity, which
        is true in few states (``vehicle-at``, not ``not-flattire``)."""
        for mask in self._arity_masks:
            mine = pos & mask
            if mine:
                return (mine & -mine).bit_length() - 1
        raise ValueError("an empty precondition mask has no anchor")

    # --------------------------------------------------------------- states
    def is_goal(self, state: int) -> bool:
        return self.goal.holds(state)

    def state_from_atoms(self, atoms: Iterable[str | AtomKey]) -> int:
        """The state in which exactly ``atoms`` hold (names like ``(at a b)`` or keys)."""
        state = 0
        for atom in atoms:
            key = parse_atom(atom) if isinstance(atom, str) else atom
            index = self.atom_index.get(key)
            if index is None:
                raise GroundingError(
                    f"atom {atom_name(key)} is not a fluent of this task (a static atom, an atom no action "
                    "can make true, or an unknown name); declare its predicate open to assert it")
            state |= 1 << index
        return state

    def with_facts(self, state: int, facts: Iterable[str | AtomKey]) -> int:
        """``state`` with ``facts`` added (the coordinator's failure facts)."""
        return state | self.state_from_atoms(facts)

    def atoms_of(self, state: int) -> list[str]:
        """The names of the atoms that hold in ``state``, in index order."""
        return [atom_name(self.atoms[i]) for i in bits(state)]

    # --------------------------------------------------------------- actions
    def applicable(self, state: int) -> list[int]:
        """Indices of the actions whose precondition holds in ``state``."""
        result = []
        anchors = state & self._anchor_mask
        while anchors:
            low = anchors & -anchors
            for pos, neg, index in self._anchored[low.bit_length() - 1]:
                if state & pos == pos and not state & neg:
                    result.append(index)
            anchors ^= low
        for action in self._unanchored:
            if action.precondition.holds(state):
                result.append(action.index)
        if self.actions.families:
            anchors = state & self._family_anchor_mask
            while anchors:
                low = anchors & -anchors
                for pos, neg, start, stop in self._family_anchored[low.bit_length() - 1]:
                    if state & pos == pos and not state & neg:
                        result.extend(range(start, stop))
                anchors ^= low
            for precondition, start, stop in self._family_unanchored:
                if precondition.holds(state):
                    result.extend(range(start, stop))
        return result

    def effect(self, action: int) -> GroundEffect:
        """The compiled ground effect of an action (compiled on first use)."""
        effect = self._effects.get(action)
        if effect is None:
            if action < len(self._bindings):
                schema, binding = self._bindings[action]
            else:
                family, values = self.actions.member(action)
                schema, binding = family.schema.action, family.binding_with(values)
            effect = _compile_effect(schema.effect, binding, self._ctx)
            self._effects[action] = effect
            self._condition_masks[action] = condition_atoms(effect)
        return effect

    def relaxed_actions(self) -> Iterator[tuple[c.Condition, GroundEffect]]:
        """``(precondition, effect)`` of every eagerly grounded action, then one pair per family.

        A family's effect is the union over its choices: a change adds (and deletes) the atoms any
        choice adds (or deletes) there. Meant for the delete relaxation, where it is exact: the
        choices share the precondition, the conditions of their ``when`` parts and their costs.
        """
        for action in self.actions.eager:
            yield action.precondition, self.effect(action.index)
        for family in self.actions.families:
            effect = self._union_effects.get(family.start)
            if effect is None:
                effect = _compile_effect(family.schema.action.effect, family.binding, self._ctx,
                                         family.schema.free_domains)
                self._union_effects[family.start] = effect
            yield family.precondition, effect

    def outcomes(self, action: int, state: int) -> list[Outcome]:
        """The outcome distribution of ``action`` in ``state`` (equal changes merged)."""
        static = self._static_outcomes.get(action)
        if static is not None:
            return static
        effect = self.effect(action)
        mask = self._condition_masks[action]
        if not mask:  # the same outcomes in every state
            static = self._static_outcomes[action] = outcome_distribution(effect, 0)
            return static
        key = (action, state & mask)
        cached = self._outcome_cache.get(key)
        if cached is None:
            cached = outcome_distribution(effect, state)
            self._outcome_cache[key] = cached
        return cached

    def transition(self, action: int, state: int) -> Transition:
        """Expected cost and distinct successors of applying ``action`` in ``state``."""
        outcomes = self.outcomes(action, state)
        successors: dict[int, float] = {}
        cost = 0.0
        for o in outcomes:
            nxt = (state & ~o.delete) | o.add
            successors[nxt] = successors.get(nxt, 0.0) + o.probability
            cost += o.probability * o.cost
        if not self.uses_costs:
            cost = 1.0
        return Transition(action, cost, tuple((p, s) for s, p in successors.items()))

    def transitions(self, state: int) -> list[Transition]:
        """One ``Transition`` per applicable action."""
        return [self.transition(a, state) for a in self.applicable(state)]

    def action_by_name(self, name: str) -> GroundAction:
        """The ground action spelled ``(schema arg ...)``."""
        key = parse_atom(name)
        index = self.actions.find(*key)
        if index is not None:
            return self.actions[index]
        for action in self.actions.eager:
            if action.schema == key[0] and action.args == key[1]:
                return action
        raise GroundingError(f"no applicable-in-principle ground action {atom_name(key)} in this task")


def parse_atom(text: str) -> AtomKey:
    """``"(at a b)"`` → ``("at", ("a", "b"))`` (case-insensitive, like PDDL)."""
    parts = text.strip().strip("()").lower().split()
    if not parts:
        raise GroundingError(f"not an atom: {text!r}")
    return parts[0], tuple(parts[1:])


# ============================================================================ grounding
@dataclass
class _Context:
    domain: m.Domain
    objects_of_type: dict[str, tuple[str, ...]]
    static_predicates: frozenset[str]
    static_true: frozenset[AtomKey]
    atom_index: dict[AtomKey, int]
    free_variables: dict[int, tuple[str, ...]] = field(default_factory=dict)
    quantified: dict[tuple, c.Condition] = field(default_factory=dict)
    free_atoms: dict[tuple, list[AtomKey]] = field(default_factory=dict)
    literals: dict[tuple[int, int], c.Literals] = field(default_factory=dict)


Keyer = Callable[[dict[str, str]], AtomKey]


def _keyer(predicate: str, terms: tuple[str, ...]) -> Keyer:
    """A function from a binding (of every variable in ``terms``) to the ground atom."""
    if not any(t.startswith("?") for t in terms):
        key = (predicate, terms)
        return lambda binding: key
    if not all(t.startswith("?") for t in terms):
        return lambda binding: (predicate, tuple([binding.get(t, t) for t in terms]))
    if len(terms) == 1:
        (term,) = terms
        return lambda binding: (predicate, (binding[term],))
    getter = itemgetter(*terms)
    return lambda binding: (predicate, getter(binding))


@dataclass(frozen=True)
class _Precondition:
    """A schema's precondition split for grounding many bindings fast.

    ``pos`` and ``neg`` make its top-level fluent atoms and negated fluent atoms from a binding;
    ``rest`` its other top-level parts, compiled by ``_compile_formula``. Top-level static
    literals and equalities are left out: ``_bindings`` only yields bindings that satisfy them.
    """

    pos: tuple[Keyer, ...]
    neg: tuple[Keyer, ...]
    rest: tuple[m.Formula, ...]
    conjunctive: bool  # the precondition is an ``and`` (else ``rest`` compiles as it stands)


def _split_precondition(pre: m.Formula, ctx: _Context) -> _Precondition:
    pos, neg, rest = [], [], []
    for lit in _top_conjuncts(pre):
        inner = lit.operand if isinstance(lit, m.Not) else lit
        if isinstance(inner, m.Equals) or (isinstance(inner, m.Atom) and inner.predicate in ctx.static_predicates):
            continue
        if isinstance(lit, m.Atom):
            pos.append(_keyer(lit.predicate, lit.args))
        elif isinstance(inner, m.Atom):
            neg.append(_keyer(inner.predicate, inner.args))
        else:
            rest.append(lit)
    return _Precondition(tuple(pos), tuple(neg), tuple(rest), isinstance(pre, m.And))


def ground(parsed: ParsedFiles, open_predicates: Iterable[str] = (), lazy: bool = True) -> GroundTask:
    """Ground ``parsed`` into a ``GroundTask`` (see the module docstring for what is pruned).

    ``lazy=False`` grounds effect-only parameters eagerly, like the others (for tests and
    benchmarks: the task is the same, with other action indices).
    """
    with _collector_paused():
        return _ground(parsed, open_predicates, lazy)


@contextmanager
def _collector_paused() -> Iterator[None]:
    """Pause Python's cycle collector, restoring it after.

    Grounding makes hundreds of thousands of long-lived objects without cycles; the collector
    would traverse them again and again and find nothing (a fifth of the time on
    rectangle-tireworld p15). Reference counting still frees everything as usual.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _ground(parsed: ParsedFiles, open_predicates: Iterable[str], lazy: bool) -> GroundTask:
    domain, problem = parsed.domain, parsed.problem
    open_predicates = frozenset(p.lower() for p in open_predicates)
    unknown = sorted(open_predicates - set(domain.predicates))
    if unknown:
        raise GroundingError(f"open predicate '{unknown[0]}' is not a predicate of domain '{domain.name}'")
    objects_of_type = _objects_of_type(domain, problem)
    changed = set(open_predicates)
    for action in domain.actions:
        _changed_predicates(action.effect, changed)
    static = frozenset(set(domain.predicates) - changed)
    init_keys = [(a.predicate, a.args) for a in problem.init]
    static_true = frozenset(k for k in init_keys if k[0] in static)
    ctx = _Context(domain, objects_of_type, static, static_true, {})

    # (schema, binding, its free schema or None, precondition parts, needs, negated atoms, adds,
    # lists of adds shared with other candidates)
    candidates: list[tuple[m.Action, dict[str, str], FreeSchema | None, _Precondition,
                           list[AtomKey], list[AtomKey], list[AtomKey], list[list[AtomKey]]]] = []
    for action in domain.actions:
        free = _free_schema(action, objects_of_type) if lazy else None
        if free is not None and free.size == 0:
            continue  # an effect-only parameter of a type without objects: no ground action
        free_domains = free.free_domains if free is not None else None
        split = _split_precondition(action.precondition, ctx)
        templates = _add_templates(action.effect, ctx, frozenset(free_domains or ()))
        if templates is not None:  # unconditional adds of plain atoms, and the others
            plain = [t.key for t in templates if not (t.guards or t.free)]
            others = [t for t in templates if t.guards or t.free]
        for binding in _bindings(action, ctx, free.free if free is not None else ()):
            needs = [key(binding) for key in split.pos]
            negated = [key(binding) for key in split.neg]
            shared: list[list[AtomKey]] = []
            if templates is not None:
                adds = [key(binding) for key in plain]
                if others:
                    adds += _template_adds(others, binding, ctx, free_domains, shared)
            else:
                adds = _relaxed_adds(action.effect, binding, ctx, free_domains)
            candidates.append((action, binding, free, split, needs, negated, adds, shared))

    reached = _relaxed_reachable([(cand[4], cand[6], cand[7]) for cand in candidates],
                                 {k for k in init_keys if k[0] not in static})
    for pred in sorted(open_predicates):
        params = domain.predicates[pred].parameters
        for args in itertools.product(*(objects_of_type.get(p.type, ()) for p in params)):
            reached.add((pred, tuple(args)))
    atoms = tuple(sorted(reached))
    atom_index = ctx.atom_index = {key: i for i, key in enumerate(atoms)}

    eager: list[GroundAction] = []
    bindings: list[tuple[m.Action, dict[str, str]]] = []
    families: list[tuple[FreeSchema, dict[str, str], c.Condition]] = []
    for action, binding, free, split, needs, negated, _, _ in candidates:
        pre = _compile_precondition(split, needs, negated, action.precondition, binding, ctx)
        if pre is None:
            continue
        if free is None:
            args = tuple(binding[p.name] for p in action.parameters)
            eager.append(GroundAction(len(eager), action.name, args, pre))
            bindings.append((action, binding))
        else:
            families.append((free, binding, pre))
    start = len(eager)
    placed = []
    for free, binding, pre in families:
        placed.append(Family(free, binding, pre, start))
        start += free.size

    init = 0
    for key in init_keys:
        if key in atom_index:
            init |= 1 << atom_index[key]
    goal = _compile_formula(problem.goal, {}, ctx, True)
    uses_costs = any(_uses_total_cost(a.effect) for a in domain.actions)
    return GroundTask(domain, problem, atoms, atom_index, init, goal, GroundActions(tuple(eager), tuple(placed)),
                      uses_costs, bindings, ctx)


def _compile_precondition(split: _Precondition, needs: list[AtomKey], negated: list[AtomKey], formula: m.Formula,
                          binding: dict[str, str], ctx: _Context) -> c.Condition | None:
    """The ground precondition, or None when it can never hold (an atom it needs is unreachable)."""
    atom_index = ctx.atom_index
    pos = neg = 0
    for key in needs:
        index = atom_index.get(key)
        if index is None:
            return None
        pos |= 1 << index
    for key in negated:
        index = atom_index.get(key)
        if index is not None:  # an unreachable atom is never true: its negation holds
            neg |= 1 << index
    if pos & neg:
        return None
    if not split.rest:
        literals = ctx.literals.get((pos, neg))
        if literals is None:  # shared: the moves of rectangle-tireworld from one cell
            literals = ctx.literals[(pos, neg)] = c.Literals(pos, neg)
        return literals
    if not split.conjunctive:
        pre = _compile_formula(formula, binding, ctx, True)
    else:
        pre = c.all_of([c.Literals(pos, neg), *(_compile_formula(f, binding, ctx, True) for f in split.rest)])
    return None if c.is_false(pre) else pre


def _free_schema(action: m.Action, objects_of_type: dict[str, tuple[str, ...]]) -> FreeSchema | None:
    """The schema's effect-only parameters, or None when it has none (or a single choice of them).

    Effect-only: in the effect's atoms, but not in the precondition nor in a ``when`` condition.
    """
    bound = _variables(action.precondition) | _effect_condition_variables(action.effect)
    in_effect = _effect_variables(action.effect)
    free = [p for p in action.parameters if p.name in in_effect and p.name not in bound]
    if not free:
        return None
    schema = FreeSchema(action, tuple(p.name for p in free), tuple(objects_of_type.get(p.type, ()) for p in free))
    return None if schema.size == 1 else schema


def _objects_of_type(domain: m.Domain, problem: m.Problem) -> dict[str, tuple[str, ...]]:
    result: dict[str, list[str]] = {t: [] for t in domain.types}
    for obj in problem.objects:
        for t in domain.types:
            if domain.is_subtype(obj.type, t):
                result[t].append(obj.name)
    return {t: tuple(dict.fromkeys(names)) for t, names in result.items()}


def _leaf_effects(effect: m.Effect) -> Iterator[m.AddEffect | m.DeleteEffect | m.NumericEffect]:
    """The atomic effects anywhere in an effect tree, whatever their conditions or probabilities."""
    if isinstance(effect, (m.AddEffect, m.DeleteEffect, m.NumericEffect)):
        yield effect
    elif isinstance(effect, m.AndEffect):
        for part in effect.parts:
            yield from _leaf_effects(part)
    elif isinstance(effect, (m.WhenEffect, m.ForallEffect)):
        yield from _leaf_effects(effect.body)
    elif isinstance(effect, m.ProbabilisticEffect):
        for _, body in effect.branches:
            yield from _leaf_effects(body)


def _changed_predicates(effect: m.Effect, out: set[str]) -> None:
    out.update(e.atom.predicate for e in _leaf_effects(effect) if not isinstance(e, m.NumericEffect))


def _has_adds(effect: m.Effect) -> bool:
    return any(isinstance(e, m.AddEffect) for e in _leaf_effects(effect))


def _uses_total_cost(effect: m.Effect) -> bool:
    return any(isinstance(e, m.NumericEffect) and e.function == "total-cost" for e in _leaf_effects(effect))


def _top_conjuncts(formula: m.Formula) -> Iterator[m.Formula]:
    if isinstance(formula, m.And):
        for part in formula.operands:
            yield from _top_conjuncts(part)
    else:
        yield formula


def _bindings(action: m.Action, ctx: _Context, skip: tuple[str, ...] = ()) -> list[dict[str, str]]:
    """Bindings of the parameters not in ``skip`` consistent with the precondition's top-level
    static literals and equalities.

    Each static literal is checked as soon as its last variable is bound, so inconsistent partial
    bindings are cut early.
    """
    parameters = [p for p in action.parameters if p.name not in skip]
    params = [p.name for p in parameters]
    position = {name: i for i, name in enumerate(params)}
    checks: list[list[m.Formula]] = [[] for _ in params]
    always: list[m.Formula] = []
    for lit in _top_conjuncts(action.precondition):
        inner = lit.operand if isinstance(lit, m.Not) else lit
        if isinstance(inner, m.Atom) and inner.predicate in ctx.static_predicates:
            terms = inner.args
        elif isinstance(inner, m.Equals):
            terms = (inner.left, inner.right)
        else:
            continue
        variables = [position[t] for t in terms if t in position]
        (checks[max(variables)] if variables else always).append(lit)
    if not all(_static_holds(lit, {}, ctx) for lit in always):
        return []
    if not params:
        return [{}]
    domains = [ctx.objects_of_type.get(p.type, ()) for p in parameters]
    # A parameter the action never mentions only multiplies identical ground actions; bind it once.
    used = _variables(action.precondition) | _effect_variables(action.effect)
    domains = [d if p in used else d[:1] for p, d in zip(params, domains)]
    generators = [_generator(params[i], checks[i], domains[i], ctx) for i in range(len(params))]
    # A generator's candidates make its atom true: that atom needs no check.
    compiled = [tuple(_static_check(lit) for lit in checks[i] if generator is None or lit is not generator[2])
                for i, generator in enumerate(generators)]
    static_true = ctx.static_true
    last = len(params) - 1
    binding: dict[str, str] = {}
    result: list[dict[str, str]] = []

    def extend(i: int) -> None:
        generator = generators[i]
        if generator is None:
            candidates = domains[i]
        else:
            args, index, _ = generator
            candidates = index.get(tuple([binding.get(a, a) for a in args]), ())
        name, check = params[i], compiled[i]
        for obj in candidates:
            binding[name] = obj
            if check and not _checks_hold(check, binding, static_true):
                continue
            if i == last:
                result.append(binding.copy())
            else:
                extend(i + 1)
        binding.pop(name, None)

    extend(0)
    return result


def _generator(param: str, checks: list[m.Formula], domain: tuple[str, ...], ctx: _Context
               ) -> tuple[tuple[str, ...], dict[tuple[str, ...], list[str]], m.Atom] | None:
    """Candidates for ``param`` from a positive static atom that binds it last, as a join index.

    Returns ``(other args, index, atom)``: the index maps the values of the other args (bound
    earlier, or constants) to the objects of ``param``'s type that make the atom true. None when no
    such atom.
    """
    for lit in checks:
        if not isinstance(lit, m.Atom) or param not in lit.args:
            continue
        others = tuple(a for a in lit.args if a != param)
        allowed = set(domain)
        index: dict[tuple[str, ...], list[str]] = {}
        for pred, values in ctx.static_true:
            if pred != lit.predicate:
                continue
            mine = {v for a, v in zip(lit.args, values) if a == param}
            if len(mine) != 1:
                continue
            (value,) = mine
            if value in allowed:
                key = tuple(v for a, v in zip(lit.args, values) if a != param)
                index.setdefault(key, []).append(value)
        return others, index, lit
    return None


def _variables(f: m.Formula) -> set[str]:
    """The variables a formula mentions."""
    if isinstance(f, m.Atom):
        return {a for a in f.args if a.startswith("?")}
    if isinstance(f, m.Equals):
        return {a for a in (f.left, f.right) if a.startswith("?")}
    if isinstance(f, m.Not):
        return _variables(f.operand)
    if isinstance(f, (m.And, m.Or)):
        return set().union(*(_variables(p) for p in f.operands))
    if isinstance(f, m.Imply):
        return _variables(f.antecedent) | _variables(f.consequent)
    return _variables(f.body) - {v.name for v in f.variables}


def _effect_variables(e: m.Effect) -> set[str]:
    """The variables an effect mentions."""
    if isinstance(e, (m.AddEffect, m.DeleteEffect)):
        return _variables(e.atom)
    if isinstance(e, m.AndEffect):
        return set().union(*(_effect_variables(p) for p in e.parts))
    if isinstance(e, m.WhenEffect):
        return _variables(e.condition) | _effect_variables(e.body)
    if isinstance(e, m.ForallEffect):
        return _effect_variables(e.body) - {v.name for v in e.variables}
    if isinstance(e, m.ProbabilisticEffect):
        return set().union(*(_effect_variables(b) for _, b in e.branches))
    return set()


def _effect_condition_variables(e: m.Effect) -> set[str]:
    """The variables the ``when`` conditions of an effect mention."""
    if isinstance(e, m.WhenEffect):
        return _variables(e.condition) | _effect_condition_variables(e.body)
    if isinstance(e, m.AndEffect):
        return set().union(*(_effect_condition_variables(p) for p in e.parts))
    if isinstance(e, m.ForallEffect):
        return _effect_condition_variables(e.body) - {v.name for v in e.variables}
    if isinstance(e, m.ProbabilisticEffect):
        return set().union(*(_effect_condition_variables(b) for _, b in e.branches))
    return set()


def _static_holds(lit: m.Formula, binding: dict[str, str], ctx: _Context) -> bool:
    if isinstance(lit, m.Not):
        return not _static_holds(lit.operand, binding, ctx)
    if isinstance(lit, m.Equals):
        return binding.get(lit.left, lit.left) == binding.get(lit.right, lit.right)
    assert isinstance(lit, m.Atom)
    return (lit.predicate, tuple(binding.get(a, a) for a in lit.args)) in ctx.static_true


StaticCheck = tuple[bool, "Keyer | None", tuple[str, ...]]  # (positive, atom maker or None for =, terms)


def _static_check(lit: m.Formula) -> StaticCheck:
    """A top-level static literal or (in)equality, compiled for ``_checks_hold``."""
    inner = lit.operand if isinstance(lit, m.Not) else lit
    if isinstance(inner, m.Equals):
        return not isinstance(lit, m.Not), None, (inner.left, inner.right)
    assert isinstance(inner, m.Atom)
    return not isinstance(lit, m.Not), _keyer(inner.predicate, inner.args), inner.args


def _checks_hold(checks: tuple[StaticCheck, ...], binding: dict[str, str], static_true: frozenset[AtomKey]) -> bool:
    """Whether every compiled static literal holds under ``binding`` (``_static_holds``, faster)."""
    for positive, key, terms in checks:
        if key is None:
            holds = binding.get(terms[0], terms[0]) == binding.get(terms[1], terms[1])
        else:
            holds = key(binding) in static_true
        if holds != positive:
            return False
    return True


FreeDomains = dict[str, tuple[str, ...]]  # effect-only parameter -> the objects it ranges over


def _relaxed_adds(effect: m.Effect, binding: dict[str, str], ctx: _Context,
                  free: FreeDomains | None = None, out: list[AtomKey] | None = None) -> list[AtomKey]:
    """The atoms ``effect`` may add under ``binding``, for every value of the ``free`` parameters
    (appended to ``out``, which is returned)."""
    if out is None:
        out = []
    if isinstance(effect, m.AddEffect):
        atom = effect.atom
        if free and not free.keys().isdisjoint(atom.args):
            out.extend(_free_atoms(atom, binding, ctx, free))
        else:
            out.append((atom.predicate, tuple([binding.get(a, a) for a in atom.args])))
    elif isinstance(effect, m.AndEffect):
        for part in effect.parts:
            _relaxed_adds(part, binding, ctx, free, out)
    elif isinstance(effect, m.WhenEffect):
        if all(_static_holds(lit, binding, ctx) for lit in _top_conjuncts(effect.condition) if _is_static_literal(lit, ctx)):
            _relaxed_adds(effect.body, binding, ctx, free, out)
    elif isinstance(effect, m.ForallEffect):
        if _has_adds(effect.body):
            inner_free = _unshadowed(free, effect.variables)
            for inner in _expand(effect.variables, binding, ctx):
                _relaxed_adds(effect.body, inner, ctx, inner_free, out)
    elif isinstance(effect, m.ProbabilisticEffect):
        for p, body in effect.branches:
            if p > 0:
                _relaxed_adds(body, binding, ctx, free, out)
    return out


@dataclass(frozen=True)
class _AddTemplate:
    """An add effect of a schema, flattened out of its effect tree: the atom and the static literals
    of the ``when`` conditions above it (it can only happen where they hold)."""

    atom: m.Atom
    guards: tuple[StaticCheck, ...]
    free: bool  # mentions an effect-only parameter
    key: Keyer  # the ground atom, from a binding of its variables (when not free)


def _add_templates(effect: m.Effect, ctx: _Context, free: frozenset[str], guards: tuple[StaticCheck, ...] = (),
                   out: list[_AddTemplate] | None = None) -> list[_AddTemplate] | None:
    """The add effects of ``effect`` as templates, or None when it has a ``forall`` with adds
    (then ``_relaxed_adds`` walks the tree, cutting each quantifier's bindings by its guards)."""
    if out is None:
        out = []
    if isinstance(effect, m.AddEffect):
        atom = effect.atom
        out.append(_AddTemplate(atom, guards, not free.isdisjoint(atom.args), _keyer(atom.predicate, atom.args)))
    elif isinstance(effect, m.AndEffect):
        for part in effect.parts:
            if _add_templates(part, ctx, free, guards, out) is None:
                return None
    elif isinstance(effect, m.WhenEffect):
        static = tuple(_static_check(lit) for lit in _top_conjuncts(effect.condition) if _is_static_literal(lit, ctx))
        return _add_templates(effect.body, ctx, free, guards + static, out)
    elif isinstance(effect, m.ForallEffect):
        if _has_adds(effect.body):
            return None
    elif isinstance(effect, m.ProbabilisticEffect):
        for p, body in effect.branches:
            if p > 0 and _add_templates(body, ctx, free, guards, out) is None:
                return None
    return out


def _template_adds(templates: list[_AddTemplate], binding: dict[str, str], ctx: _Context,
                   free: FreeDomains | None, shared: list[list[AtomKey]]) -> list[AtomKey]:
    """What ``_relaxed_adds`` returns, from the schema's add templates; the atoms of a template with
    effect-only variables go to ``shared`` instead, as one cached list (the same for many bindings)."""
    out: list[AtomKey] = []
    static_true = ctx.static_true
    for t in templates:
        if t.guards and not _checks_hold(t.guards, binding, static_true):
            continue
        if t.free:
            shared.append(_free_atoms(t.atom, binding, ctx, free))
        else:
            out.append(t.key(binding))
    return out


def _free_atoms(atom: m.Atom, binding: dict[str, str], ctx: _Context, free: FreeDomains) -> list[AtomKey]:
    """The ground atoms ``atom`` stands for under ``binding``, one per value of its free variables."""
    variables = tuple(dict.fromkeys(a for a in atom.args if a in free))
    domains = [free[v] for v in variables]
    # Domains are the long-lived tuples of objects_of_type, atoms part of the parsed model: ids are stable.
    key = (id(atom), tuple(map(id, domains)), tuple(a if a in free else binding.get(a, a) for a in atom.args))
    cached = ctx.free_atoms.get(key)
    if cached is None:
        cached = []
        for values in itertools.product(*domains):
            chosen = dict(zip(variables, values))
            cached.append((atom.predicate, tuple(chosen[a] if a in chosen else binding.get(a, a) for a in atom.args)))
        ctx.free_atoms[key] = cached
    return cached


def _unshadowed(free: FreeDomains | None, variables: tuple[m.TypedName, ...]) -> FreeDomains | None:
    """``free`` without the names a ``forall`` rebinds."""
    if not free:
        return free
    names = {v.name for v in variables}
    return free if names.isdisjoint(free) else {k: d for k, d in free.items() if k not in names}


def _is_static_literal(lit: m.Formula, ctx: _Context) -> bool:
    inner = lit.operand if isinstance(lit, m.Not) else lit
    return isinstance(inner, m.Equals) or (isinstance(inner, m.Atom) and inner.predicate in ctx.static_predicates)


def _expand(variables: tuple[m.TypedName, ...], binding: dict[str, str], ctx: _Context) -> Iterator[dict[str, str]]:
    for values in itertools.product(*(ctx.objects_of_type.get(v.type, ()) for v in variables)):
        inner = dict(binding)
        inner.update(zip((v.name for v in variables), values))
        yield inner


def _relaxed_reachable(candidates: list[tuple[list[AtomKey], list[AtomKey], list[list[AtomKey]]]],
                       init: set[AtomKey]) -> set[AtomKey]:
    """Atoms reachable under delete relaxation from ``(needs, adds, shared adds)`` triples
    (counting algorithm, linear in the candidates; a shared list of adds is added once)."""
    reached = set(init)
    waiting: dict[AtomKey, list[int]] = {}
    missing = []
    queue = list(reached)
    done: set[int] = set()  # ids of the shared lists added

    def fire(adds: list[AtomKey], shared: list[list[AtomKey]]) -> None:
        for chunk in (adds, *shared):
            if chunk is not adds:
                if id(chunk) in done:
                    continue
                done.add(id(chunk))
            for k in chunk:
                if k not in reached:
                    reached.add(k)
                    queue.append(k)

    for i, (needs, adds, shared) in enumerate(candidates):
        unmet = {k for k in needs if k not in reached}
        missing.append(len(unmet))
        for k in unmet:
            waiting.setdefault(k, []).append(i)
        if not unmet:
            fire(adds, shared)
    while queue:
        key = queue.pop()
        for i in waiting.pop(key, ()):
            missing[i] -= 1
            if missing[i] == 0:
                fire(candidates[i][1], candidates[i][2])
    return reached


def _compile_formula(f: m.Formula, binding: dict[str, str], ctx: _Context, positive: bool) -> c.Condition:
    """The ground condition for ``f`` (``positive=False``: for its negation), simplified."""
    if isinstance(f, m.Atom):
        key = (f.predicate, tuple(binding.get(a, a) for a in f.args))
        if f.predicate in ctx.static_predicates:
            return c.TRUE if (key in ctx.static_true) == positive else c.FALSE
        index = ctx.atom_index.get(key)
        if index is None:  # never true in a reachable state
            return c.FALSE if positive else c.TRUE
        return c.Literals(1 << index, 0) if positive else c.Literals(0, 1 << index)
    if isinstance(f, m.Equals):
        same = binding.get(f.left, f.left) == binding.get(f.right, f.right)
        return c.TRUE if same == positive else c.FALSE
    if isinstance(f, m.Not):
        return _compile_formula(f.operand, binding, ctx, not positive)
    if isinstance(f, (m.And, m.Or)):
        parts = (_compile_formula(p, binding, ctx, positive) for p in f.operands)
        conjunctive = isinstance(f, m.And) == positive
        return c.all_of(parts) if conjunctive else c.any_of(parts)
    if isinstance(f, m.Imply):
        return _compile_formula(m.Or((m.Not(f.antecedent), f.consequent)), binding, ctx, positive)
    if isinstance(f, (m.Exists, m.Forall)):
        # Quantified parts often ignore the action's parameters (zenotravel: "no one is boarding"),
        # so compile each once per binding of the variables they do use.
        free = ctx.free_variables.get(id(f))
        if free is None:
            free = ctx.free_variables[id(f)] = tuple(sorted(_variables(f)))
        key = (id(f), positive, tuple(binding.get(v, v) for v in free))
        cached = ctx.quantified.get(key)
        if cached is None:
            parts = (_compile_formula(f.body, inner, ctx, positive) for inner in _expand(f.variables, binding, ctx))
            conjunctive = isinstance(f, m.Forall) == positive
            cached = ctx.quantified[key] = c.all_of(parts) if conjunctive else c.any_of(parts)
        return cached
    raise TypeError(f"not a formula: {f!r}")


def _compile_effect(e: m.Effect, binding: dict[str, str], ctx: _Context, free: FreeDomains | None = None
                    ) -> GroundEffect:
    """The ground effect for ``e``; deterministic parts of a conjunction merge into one ``Change``.

    With ``free`` (effect-only parameters and their objects), an atom over them stands for all of its
    ground atoms: the union over the choices that ``GroundTask.relaxed_actions`` describes.
    """
    if isinstance(e, (m.AddEffect, m.DeleteEffect)):
        if free and not free.keys().isdisjoint(e.atom.args):
            mask = 0
            for key in _free_atoms(e.atom, binding, ctx, free):
                index = ctx.atom_index.get(key)
                if index is not None:
                    mask |= 1 << index
        else:
            index = ctx.atom_index.get((e.atom.predicate, tuple([binding.get(a, a) for a in e.atom.args])))
            mask = 0 if index is None else 1 << index
        if not mask:
            return NOTHING
        return Change(mask, 0) if isinstance(e, m.AddEffect) else Change(0, mask)
    if isinstance(e, m.NumericEffect):
        return Change(0, 0, float(e.amount)) if e.function == "total-cost" else NOTHING
    if isinstance(e, m.WhenEffect):
        condition = _compile_formula(e.condition, binding, ctx, True)
        if c.is_false(condition):
            return NOTHING
        body = _compile_effect(e.body, binding, ctx, free)
        if c.is_true(condition) or body == NOTHING:
            return body
        return GroundWhen(condition, body)
    if isinstance(e, m.ProbabilisticEffect):
        branches = []
        for p, body in e.branches:
            if p > 0:
                branches.append((float(p), _compile_effect(body, binding, ctx, free)))
        if not branches or all(b == NOTHING for _, b in branches):
            return NOTHING
        if len(branches) == 1 and branches[0][0] == 1.0:
            return branches[0][1]
        return GroundProbabilistic(tuple(branches))
    if isinstance(e, m.ForallEffect):
        inner_free = _unshadowed(free, e.variables)
        parts = [_compile_effect(e.body, inner, ctx, inner_free) for inner in _expand(e.variables, binding, ctx)]
        return _conjoin(parts)
    if isinstance(e, m.AndEffect):
        return _conjoin([_compile_effect(p, binding, ctx, free) for p in e.parts])
    raise TypeError(f"not an effect: {e!r}")


def _conjoin(parts: list[GroundEffect]) -> GroundEffect:
    add = delete = 0
    cost = 0.0
    rest: list[GroundEffect] = []
    for part in parts:
        if isinstance(part, GroundAnd):
            parts.extend(part.parts)  # flattened: the list grows while we walk it
        elif isinstance(part, Change):
            add, delete, cost = add | part.add, delete | part.delete, cost + part.cost
        else:
            rest.append(part)
    change = Change(add, delete, cost)
    if not rest:
        return change
    if change != NOTHING:
        rest.insert(0, change)
    return rest[0] if len(rest) == 1 else GroundAnd(tuple(rest))
