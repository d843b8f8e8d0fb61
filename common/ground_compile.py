"""Lifted formulas and effects compiled into ground conditions and effects over a task's atom
indices, with the static facts evaluated away (see :mod:`common.grounding`)."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from operator import itemgetter

from common import conditions as c
from common.effects import NOTHING, Change, GroundAnd, GroundEffect, GroundProbabilistic, GroundWhen
from common.ground_actions import AtomKey
from common.ppddl import model as m


@dataclass
class GroundingContext:
    """What grounding knows of a problem that compiling needs: its objects, its static facts and
    the fluent atoms' indices, and caches of compiled parts."""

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


def keyer(predicate: str, terms: tuple[str, ...]) -> Keyer:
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


def top_conjuncts(formula: m.Formula) -> Iterator[m.Formula]:
    if isinstance(formula, m.And):
        for part in formula.operands:
            yield from top_conjuncts(part)
    else:
        yield formula


def formula_variables(f: m.Formula) -> set[str]:
    """The variables a formula mentions."""
    if isinstance(f, m.Atom):
        return {a for a in f.args if a.startswith("?")}
    if isinstance(f, m.Equals):
        return {a for a in (f.left, f.right) if a.startswith("?")}
    if isinstance(f, m.Not):
        return formula_variables(f.operand)
    if isinstance(f, (m.And, m.Or)):
        return set().union(*(formula_variables(p) for p in f.operands))
    if isinstance(f, m.Imply):
        return formula_variables(f.antecedent) | formula_variables(f.consequent)
    return formula_variables(f.body) - {v.name for v in f.variables}


def static_holds(lit: m.Formula, binding: dict[str, str], ctx: GroundingContext) -> bool:
    if isinstance(lit, m.Not):
        return not static_holds(lit.operand, binding, ctx)
    if isinstance(lit, m.Equals):
        return binding.get(lit.left, lit.left) == binding.get(lit.right, lit.right)
    assert isinstance(lit, m.Atom)
    return (lit.predicate, tuple(binding.get(a, a) for a in lit.args)) in ctx.static_true


StaticCheck = tuple[bool, "Keyer | None", tuple[str, ...]]  # (positive, atom maker or None for =, terms)


def static_check(lit: m.Formula) -> StaticCheck:
    """A top-level static literal or (in)equality, compiled for ``checks_hold``."""
    inner = lit.operand if isinstance(lit, m.Not) else lit
    if isinstance(inner, m.Equals):
        return not isinstance(lit, m.Not), None, (inner.left, inner.right)
    assert isinstance(inner, m.Atom)
    return not isinstance(lit, m.Not), keyer(inner.predicate, inner.args), inner.args


def checks_hold(checks: tuple[StaticCheck, ...], binding: dict[str, str], static_true: frozenset[AtomKey]) -> bool:
    """Whether every compiled static literal holds under ``binding`` (``static_holds``, faster)."""
    for positive, key, terms in checks:
        if key is None:
            holds = binding.get(terms[0], terms[0]) == binding.get(terms[1], terms[1])
        else:
            holds = key(binding) in static_true
        if holds != positive:
            return False
    return True


FreeDomains = dict[str, tuple[str, ...]]  # effect-only parameter -> the objects it ranges over


def free_atoms(atom: m.Atom, binding: dict[str, str], ctx: GroundingContext, free: FreeDomains) -> list[AtomKey]:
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


def unshadowed(free: FreeDomains | None, variables: tuple[m.TypedName, ...]) -> FreeDomains | None:
    """``free`` without the names a ``forall`` rebinds."""
    if not free:
        return free
    names = {v.name for v in variables}
    return free if names.isdisjoint(free) else {k: d for k, d in free.items() if k not in names}


def is_static_literal(lit: m.Formula, ctx: GroundingContext) -> bool:
    inner = lit.operand if isinstance(lit, m.Not) else lit
    return isinstance(inner, m.Equals) or (isinstance(inner, m.Atom) and inner.predicate in ctx.static_predicates)


def expand_bindings(variables: tuple[m.TypedName, ...], binding: dict[str, str], ctx: GroundingContext) -> Iterator[dict[str, str]]:
    for values in itertools.product(*(ctx.objects_of_type.get(v.type, ()) for v in variables)):
        inner = dict(binding)
        inner.update(zip((v.name for v in variables), values))
        yield inner


def compile_formula(f: m.Formula, binding: dict[str, str], ctx: GroundingContext, positive: bool) -> c.Condition:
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
        return compile_formula(f.operand, binding, ctx, not positive)
    if isinstance(f, (m.And, m.Or)):
        parts = (compile_formula(p, binding, ctx, positive) for p in f.operands)
        conjunctive = isinstance(f, m.And) == positive
        return c.all_of(parts) if conjunctive else c.any_of(parts)
    if isinstance(f, m.Imply):
        return compile_formula(m.Or((m.Not(f.antecedent), f.consequent)), binding, ctx, positive)
    if isinstance(f, (m.Exists, m.Forall)):
        # Quantified parts often ignore the action's parameters (zenotravel: "no one is boarding"),
        # so compile each once per binding of the variables they do use.
        free = ctx.free_variables.get(id(f))
        if free is None:
            free = ctx.free_variables[id(f)] = tuple(sorted(formula_variables(f)))
        key = (id(f), positive, tuple(binding.get(v, v) for v in free))
        cached = ctx.quantified.get(key)
        if cached is None:
            parts = (compile_formula(f.body, inner, ctx, positive) for inner in expand_bindings(f.variables, binding, ctx))
            conjunctive = isinstance(f, m.Forall) == positive
            cached = ctx.quantified[key] = c.all_of(parts) if conjunctive else c.any_of(parts)
        return cached
    raise TypeError(f"not a formula: {f!r}")


def compile_effect(e: m.Effect, binding: dict[str, str], ctx: GroundingContext, free: FreeDomains | None = None
                    ) -> GroundEffect:
    """The ground effect for ``e``; deterministic parts of a conjunction merge into one ``Change``.

    With ``free`` (effect-only parameters and their objects), an atom over them stands for all of its
    ground atoms: the union over the choices that ``GroundTask.relaxed_actions`` describes.
    """
    if isinstance(e, (m.AddEffect, m.DeleteEffect)):
        if free and not free.keys().isdisjoint(e.atom.args):
            mask = 0
            for key in free_atoms(e.atom, binding, ctx, free):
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
        condition = compile_formula(e.condition, binding, ctx, True)
        if c.is_false(condition):
            return NOTHING
        body = compile_effect(e.body, binding, ctx, free)
        if c.is_true(condition) or body == NOTHING:
            return body
        return GroundWhen(condition, body)
    if isinstance(e, m.ProbabilisticEffect):
        branches = []
        for p, body in e.branches:
            if p > 0:
                branches.append((float(p), compile_effect(body, binding, ctx, free)))
        if not branches or all(b == NOTHING for _, b in branches):
            return NOTHING
        if len(branches) == 1 and branches[0][0] == 1.0:
            return branches[0][1]
        return GroundProbabilistic(tuple(branches))
    if isinstance(e, m.ForallEffect):
        inner_free = unshadowed(free, e.variables)
        parts = [compile_effect(e.body, inner, ctx, inner_free) for inner in expand_bindings(e.variables, binding, ctx)]
        return conjoin(parts)
    if isinstance(e, m.AndEffect):
        return conjoin([compile_effect(p, binding, ctx, free) for p in e.parts])
    raise TypeError(f"not an effect: {e!r}")


def conjoin(parts: list[GroundEffect]) -> GroundEffect:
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
