"""Grounding: the lifted PPDDL model compiled into a task the SSP solver can run fast on.

Fluent atoms get integer indices and a state is an ``int`` bit set. Static predicates (never
changed by an action) are evaluated away at grounding; relaxed reachability from the initial state
(every outcome's adds, deletes ignored) prunes actions that can never be applied and atoms that can
never become true. Effects are compiled lazily, on the first request for an action's outcomes,
since some IPPC actions quantify over thousands of objects that a solve never touches.

``open_predicates`` names predicates whose atoms may be asserted from outside after grounding (the
coordinator adds failure facts such as ``(obstructs traj can)`` and replans): their atoms are kept
as fluents even when no action adds them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Iterable, Iterator

from common import conditions as c
from common.bitset import bits
from common.effects import (
    NOTHING, Change, GroundAnd, GroundEffect, GroundProbabilistic, GroundWhen, Outcome,
    condition_atoms, outcome_distribution,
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


@dataclass
class GroundTask:
    """A grounded PPDDL problem over bit-set states.

    ``uses_costs`` is true when the domain states action costs with ``(increase (total-cost) N)``;
    otherwise every action costs 1.
    """

    domain: m.Domain
    problem: m.Problem
    atoms: tuple[AtomKey, ...]
    atom_index: dict[AtomKey, int]
    init: int
    goal: c.Condition
    actions: tuple[GroundAction, ...]
    uses_costs: bool
    _bindings: list[tuple[m.Action, dict[str, str]]] = field(repr=False)
    _ctx: "_Context" = field(repr=False)
    _effects: dict[int, GroundEffect] = field(default_factory=dict, repr=False)
    _static_outcomes: dict[int, list[Outcome]] = field(default_factory=dict, repr=False)
    _condition_masks: dict[int, int] = field(default_factory=dict, repr=False)
    _outcome_cache: dict[tuple[int, int], list[Outcome]] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self._anchored: dict[int, list[tuple[int, int, int]]] = {}
        self._unanchored: list[GroundAction] = []
        self._anchor_mask = 0
        for action in self.actions:
            pre = action.precondition
            if isinstance(pre, c.Literals) and pre.pos:
                anchor = _rarest_bit(pre.pos, self.atoms)
                self._anchored.setdefault(anchor, []).append((pre.pos, pre.neg, action.index))
                self._anchor_mask |= 1 << anchor
            else:
                self._unanchored.append(action)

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
        return result

    def effect(self, action: int) -> GroundEffect:
        """The compiled ground effect of an action (compiled on first use)."""
        effect = self._effects.get(action)
        if effect is None:
            schema, binding = self._bindings[action]
            effect = _compile_effect(schema.effect, binding, self._ctx)
            self._effects[action] = effect
            mask = condition_atoms(effect)
            self._condition_masks[action] = mask
            if not mask:
                self._static_outcomes[action] = outcome_distribution(effect, 0)
        return effect

    def outcomes(self, action: int, state: int) -> list[Outcome]:
        """The outcome distribution of ``action`` in ``state`` (equal changes merged)."""
        static = self._static_outcomes.get(action)
        if static is not None:
            return static
        effect = self.effect(action)
        static = self._static_outcomes.get(action)
        if static is not None:
            return static
        key = (action, state & self._condition_masks[action])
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
        for action in self.actions:
            if action.schema == key[0] and action.args == key[1]:
                return action
        raise GroundingError(f"no applicable-in-principle ground action {atom_name(key)} in this task")


def parse_atom(text: str) -> AtomKey:
    """``"(at a b)"`` → ``("at", ("a", "b"))`` (case-insensitive, like PDDL)."""
    parts = text.strip().strip("()").lower().split()
    if not parts:
        raise GroundingError(f"not an atom: {text!r}")
    return parts[0], tuple(parts[1:])


def _rarest_bit(mask: int, atoms: tuple[AtomKey, ...]) -> int:
    """The precondition atom to index an action by: one of a predicate with many ground atoms,
    which is true in few states (``vehicle-at``, not ``not-flattire``)."""
    best, best_arity = -1, -1
    while mask:
        low = mask & -mask
        bit = low.bit_length() - 1
        arity = len(atoms[bit][1])
        if arity > best_arity:
            best, best_arity = bit, arity
        mask ^= low
    return best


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


def ground(parsed: ParsedFiles, open_predicates: Iterable[str] = ()) -> GroundTask:
    """Ground ``parsed`` into a ``GroundTask`` (see the module docstring for what is pruned)."""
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

    candidates: list[tuple[m.Action, dict[str, str], list[AtomKey], list[AtomKey]]] = []
    for action in domain.actions:
        has_adds = _has_adds(action.effect)
        for binding in _bindings(action, ctx):
            needs = _relaxed_needs(action.precondition, binding, ctx)
            adds = list(_relaxed_adds(action.effect, binding, ctx)) if has_adds else []
            candidates.append((action, binding, needs, adds))

    reached = _relaxed_reachable(candidates, {k for k in init_keys if k[0] not in static})
    for pred in sorted(open_predicates):
        params = domain.predicates[pred].parameters
        for args in itertools.product(*(objects_of_type.get(p.type, ()) for p in params)):
            reached.add((pred, tuple(args)))
    atoms = tuple(sorted(reached))
    ctx.atom_index = {key: i for i, key in enumerate(atoms)}

    actions: list[GroundAction] = []
    bindings: list[tuple[m.Action, dict[str, str]]] = []
    for action, binding, needs, _ in candidates:
        if any(k not in reached for k in needs):
            continue
        pre = _compile_formula(action.precondition, binding, ctx, True)
        if c.is_false(pre):
            continue
        args = tuple(binding[p.name] for p in action.parameters)
        actions.append(GroundAction(len(actions), action.name, args, pre))
        bindings.append((action, binding))

    init = 0
    for key in init_keys:
        if key in ctx.atom_index:
            init |= 1 << ctx.atom_index[key]
    goal = _compile_formula(problem.goal, {}, ctx, True)
    uses_costs = any(_uses_total_cost(a.effect) for a in domain.actions)
    return GroundTask(domain, problem, atoms, ctx.atom_index, init, goal, tuple(actions), uses_costs, bindings, ctx)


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


def _bindings(action: m.Action, ctx: _Context) -> Iterator[dict[str, str]]:
    """Parameter bindings consistent with the precondition's top-level static literals.

    Each static literal is checked as soon as its last variable is bound, so inconsistent partial
    bindings are cut early.
    """
    params = [p.name for p in action.parameters]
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
        return
    domains = [ctx.objects_of_type.get(p.type, ()) for p in action.parameters]
    # A parameter the action never mentions only multiplies identical ground actions
    # (rectangle-tireworld's recovery action has two: 810,000 copies on p13); bind it once.
    used = _variables(action.precondition) | _effect_variables(action.effect)
    domains = [d if p in used else d[:1] for p, d in zip(params, domains)]
    generators = [_generator(params[i], checks[i], domains[i], ctx) for i in range(len(params))]
    binding: dict[str, str] = {}

    def extend(i: int) -> Iterator[dict[str, str]]:
        if i == len(params):
            yield dict(binding)
            return
        generator = generators[i]
        if generator is None:
            candidates = domains[i]
        else:
            args, index = generator
            candidates = index.get(tuple(binding.get(a, a) for a in args), ())
        for obj in candidates:
            binding[params[i]] = obj
            if all(_static_holds(lit, binding, ctx) for lit in checks[i]):
                yield from extend(i + 1)
        binding.pop(params[i], None)

    yield from extend(0)


def _generator(param: str, checks: list[m.Formula], domain: tuple[str, ...], ctx: _Context
               ) -> tuple[tuple[str, ...], dict[tuple[str, ...], list[str]]] | None:
    """Candidates for ``param`` from a positive static atom that binds it last, as a join index.

    Returns ``(other args, index)``: the index maps the values of the other args (bound earlier, or
    constants) to the objects of ``param``'s type that make the atom true. None when no such atom.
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
        return others, index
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


def _static_holds(lit: m.Formula, binding: dict[str, str], ctx: _Context) -> bool:
    if isinstance(lit, m.Not):
        return not _static_holds(lit.operand, binding, ctx)
    if isinstance(lit, m.Equals):
        return binding.get(lit.left, lit.left) == binding.get(lit.right, lit.right)
    assert isinstance(lit, m.Atom)
    return (lit.predicate, tuple(binding.get(a, a) for a in lit.args)) in ctx.static_true


def _relaxed_needs(pre: m.Formula, binding: dict[str, str], ctx: _Context) -> list[AtomKey]:
    return [
        (lit.predicate, tuple(binding.get(a, a) for a in lit.args))
        for lit in _top_conjuncts(pre)
        if isinstance(lit, m.Atom) and lit.predicate not in ctx.static_predicates
    ]


def _relaxed_adds(effect: m.Effect, binding: dict[str, str], ctx: _Context) -> Iterator[AtomKey]:
    if isinstance(effect, m.AddEffect):
        yield effect.atom.predicate, tuple(binding.get(a, a) for a in effect.atom.args)
    elif isinstance(effect, m.AndEffect):
        for part in effect.parts:
            yield from _relaxed_adds(part, binding, ctx)
    elif isinstance(effect, m.WhenEffect):
        if all(_static_holds(lit, binding, ctx) for lit in _top_conjuncts(effect.condition) if _is_static_literal(lit, ctx)):
            yield from _relaxed_adds(effect.body, binding, ctx)
    elif isinstance(effect, m.ForallEffect):
        if _has_adds(effect.body):
            for inner in _expand(effect.variables, binding, ctx):
                yield from _relaxed_adds(effect.body, inner, ctx)
    elif isinstance(effect, m.ProbabilisticEffect):
        for p, body in effect.branches:
            if p > 0:
                yield from _relaxed_adds(body, binding, ctx)


def _is_static_literal(lit: m.Formula, ctx: _Context) -> bool:
    inner = lit.operand if isinstance(lit, m.Not) else lit
    return isinstance(inner, m.Equals) or (isinstance(inner, m.Atom) and inner.predicate in ctx.static_predicates)


def _expand(variables: tuple[m.TypedName, ...], binding: dict[str, str], ctx: _Context) -> Iterator[dict[str, str]]:
    for values in itertools.product(*(ctx.objects_of_type.get(v.type, ()) for v in variables)):
        inner = dict(binding)
        inner.update(zip((v.name for v in variables), values))
        yield inner


def _relaxed_reachable(candidates: list[tuple[m.Action, dict[str, str], list[AtomKey], list[AtomKey]]],
                       init: set[AtomKey]) -> set[AtomKey]:
    """Atoms reachable under delete relaxation (counting algorithm, linear in the candidates)."""
    reached = set(init)
    waiting: dict[AtomKey, list[int]] = {}
    missing = []
    queue = list(reached)
    for i, (_, _, needs, adds) in enumerate(candidates):
        unmet = {k for k in needs if k not in reached}
        missing.append(len(unmet))
        for k in unmet:
            waiting.setdefault(k, []).append(i)
        if not unmet:
            for k in adds:
                if k not in reached:
                    reached.add(k)
                    queue.append(k)
    while queue:
        key = queue.pop()
        for i in waiting.pop(key, ()):
            missing[i] -= 1
            if missing[i] == 0:
                for k in candidates[i][3]:
                    if k not in reached:
                        reached.add(k)
                        queue.append(k)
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


def _compile_effect(e: m.Effect, binding: dict[str, str], ctx: _Context) -> GroundEffect:
    """The ground effect for ``e``; deterministic parts of a conjunction merge into one ``Change``."""
    if isinstance(e, (m.AddEffect, m.DeleteEffect)):
        key = (e.atom.predicate, tuple(binding.get(a, a) for a in e.atom.args))
        index = ctx.atom_index.get(key)
        if index is None:
            return NOTHING
        return Change(1 << index, 0) if isinstance(e, m.AddEffect) else Change(0, 1 << index)
    if isinstance(e, m.NumericEffect):
        return Change(0, 0, float(e.amount)) if e.function == "total-cost" else NOTHING
    if isinstance(e, m.WhenEffect):
        condition = _compile_formula(e.condition, binding, ctx, True)
        if c.is_false(condition):
            return NOTHING
        body = _compile_effect(e.body, binding, ctx)
        if c.is_true(condition) or body == NOTHING:
            return body
        return GroundWhen(condition, body)
    if isinstance(e, m.ProbabilisticEffect):
        branches = []
        for p, body in e.branches:
            if p > 0:
                branches.append((float(p), _compile_effect(body, binding, ctx)))
        if not branches or all(b == NOTHING for _, b in branches):
            return NOTHING
        if len(branches) == 1 and branches[0][0] == 1.0:
            return branches[0][1]
        return GroundProbabilistic(tuple(branches))
    if isinstance(e, m.ForallEffect):
        parts = [_compile_effect(e.body, inner, ctx) for inner in _expand(e.variables, binding, ctx)]
        return _conjoin(parts)
    if isinstance(e, m.AndEffect):
        return _conjoin([_compile_effect(p, binding, ctx) for p in e.parts])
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
