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

This module is the procedure; the task it builds is :mod:`common.ground_task` (over the actions of
:mod:`common.ground_actions`), compiled by :mod:`common.ground_compile` and pruned by
:mod:`common.ground_reach`.
"""

from __future__ import annotations

import gc
import itertools
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from common import conditions as c
from common.ground_actions import (
    AtomKey,
    Family,
    FreeSchema,
    GroundAction,
    GroundActions,
    GroundingError,
    Transition,
    atom_name,
    parse_atom,
)
from common.ground_compile import (
    GroundingContext,
    Keyer,
    checks_hold,
    compile_formula,
    formula_variables,
    keyer,
    static_check,
    static_holds,
    top_conjuncts,
)
from common.ground_reach import (
    add_templates,
    leaf_effects,
    relaxed_adds,
    relaxed_reachable,
    template_adds,
)
from common.ground_task import GroundTask
from common.ppddl import model as m
from common.ppddl.parser import ParsedFiles

__all__ = ["AtomKey", "Family", "FreeSchema", "GroundAction", "GroundActions", "GroundTask",
           "GroundingError", "Transition", "atom_name", "ground", "parse_atom"]


@dataclass(frozen=True)
class _Precondition:
    """A schema's precondition split for grounding many bindings fast.

    ``pos`` and ``neg`` make its top-level fluent atoms and negated fluent atoms from a binding;
    ``rest`` its other top-level parts, compiled by ``compile_formula``. Top-level static
    literals and equalities are left out: ``_bindings`` only yields bindings that satisfy them.
    """

    pos: tuple[Keyer, ...]
    neg: tuple[Keyer, ...]
    rest: tuple[m.Formula, ...]
    conjunctive: bool  # the precondition is an ``and`` (else ``rest`` compiles as it stands)


def _split_precondition(pre: m.Formula, ctx: GroundingContext) -> _Precondition:
    pos, neg, rest = [], [], []
    for lit in top_conjuncts(pre):
        inner = lit.operand if isinstance(lit, m.Not) else lit
        if isinstance(inner, m.Equals) or (isinstance(inner, m.Atom) and inner.predicate in ctx.static_predicates):
            continue
        if isinstance(lit, m.Atom):
            pos.append(keyer(lit.predicate, lit.args))
        elif isinstance(inner, m.Atom):
            neg.append(keyer(inner.predicate, inner.args))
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
    ctx = GroundingContext(domain, objects_of_type, static, static_true, {})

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
        templates = add_templates(action.effect, ctx, frozenset(free_domains or ()))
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
                    adds += template_adds(others, binding, ctx, free_domains, shared)
            else:
                adds = relaxed_adds(action.effect, binding, ctx, free_domains)
            candidates.append((action, binding, free, split, needs, negated, adds, shared))

    reached = relaxed_reachable([(cand[4], cand[6], cand[7]) for cand in candidates],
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
    goal = compile_formula(problem.goal, {}, ctx, True)
    uses_costs = any(_uses_total_cost(a.effect) for a in domain.actions)
    return GroundTask(domain, problem, atoms, atom_index, init, goal, GroundActions(tuple(eager), tuple(placed)),
                      uses_costs, bindings, ctx)


def _compile_precondition(split: _Precondition, needs: list[AtomKey], negated: list[AtomKey], formula: m.Formula,
                          binding: dict[str, str], ctx: GroundingContext) -> c.Condition | None:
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
        pre = compile_formula(formula, binding, ctx, True)
    else:
        pre = c.all_of([c.Literals(pos, neg), *(compile_formula(f, binding, ctx, True) for f in split.rest)])
    return None if c.is_false(pre) else pre


def _free_schema(action: m.Action, objects_of_type: dict[str, tuple[str, ...]]) -> FreeSchema | None:
    """The schema's effect-only parameters, or None when it has none (or a single choice of them).

    Effect-only: in the effect's atoms, but not in the precondition nor in a ``when`` condition.
    """
    bound = formula_variables(action.precondition) | _effect_condition_variables(action.effect)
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


def _changed_predicates(effect: m.Effect, out: set[str]) -> None:
    out.update(e.atom.predicate for e in leaf_effects(effect) if not isinstance(e, m.NumericEffect))


def _uses_total_cost(effect: m.Effect) -> bool:
    return any(isinstance(e, m.NumericEffect) and e.function == "total-cost" for e in leaf_effects(effect))


def _bindings(action: m.Action, ctx: GroundingContext, skip: tuple[str, ...] = ()) -> list[dict[str, str]]:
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
    for lit in top_conjuncts(action.precondition):
        inner = lit.operand if isinstance(lit, m.Not) else lit
        if isinstance(inner, m.Atom) and inner.predicate in ctx.static_predicates:
            terms = inner.args
        elif isinstance(inner, m.Equals):
            terms = (inner.left, inner.right)
        else:
            continue
        variables = [position[t] for t in terms if t in position]
        (checks[max(variables)] if variables else always).append(lit)
    if not all(static_holds(lit, {}, ctx) for lit in always):
        return []
    if not params:
        return [{}]
    domains = [ctx.objects_of_type.get(p.type, ()) for p in parameters]
    # A parameter the action never mentions only multiplies identical ground actions; bind it once.
    used = formula_variables(action.precondition) | _effect_variables(action.effect)
    domains = [d if p in used else d[:1] for p, d in zip(params, domains)]
    generators = [_generator(params[i], checks[i], domains[i], ctx) for i in range(len(params))]
    # A generator's candidates make its atom true: that atom needs no check.
    compiled = [tuple(static_check(lit) for lit in checks[i] if generator is None or lit is not generator[2])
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
            if check and not checks_hold(check, binding, static_true):
                continue
            if i == last:
                result.append(binding.copy())
            else:
                extend(i + 1)
        binding.pop(name, None)

    extend(0)
    return result


def _generator(param: str, checks: list[m.Formula], domain: tuple[str, ...], ctx: GroundingContext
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


def _effect_variables(e: m.Effect) -> set[str]:
    """The variables an effect mentions."""
    if isinstance(e, (m.AddEffect, m.DeleteEffect)):
        return formula_variables(e.atom)
    if isinstance(e, m.AndEffect):
        return set().union(*(_effect_variables(p) for p in e.parts))
    if isinstance(e, m.WhenEffect):
        return formula_variables(e.condition) | _effect_variables(e.body)
    if isinstance(e, m.ForallEffect):
        return _effect_variables(e.body) - {v.name for v in e.variables}
    if isinstance(e, m.ProbabilisticEffect):
        return set().union(*(_effect_variables(b) for _, b in e.branches))
    return set()


def _effect_condition_variables(e: m.Effect) -> set[str]:
    """The variables the ``when`` conditions of an effect mention."""
    if isinstance(e, m.WhenEffect):
        return formula_variables(e.condition) | _effect_condition_variables(e.body)
    if isinstance(e, m.AndEffect):
        return set().union(*(_effect_condition_variables(p) for p in e.parts))
    if isinstance(e, m.ForallEffect):
        return _effect_condition_variables(e.body) - {v.name for v in e.variables}
    if isinstance(e, m.ProbabilisticEffect):
        return set().union(*(_effect_condition_variables(b) for _, b in e.branches))
    return set()
