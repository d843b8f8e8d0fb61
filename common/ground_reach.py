"""Relaxed reachability at grounding time: which atoms an action may add (its deletes and
probabilities ignored), and which atoms are reachable from the initial state that way (see
:mod:`common.grounding`)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from common.ground_actions import AtomKey
from common.ground_compile import (
    FreeDomains,
    GroundingContext,
    Keyer,
    StaticCheck,
    checks_hold,
    expand_bindings,
    free_atoms,
    is_static_literal,
    keyer,
    static_check,
    static_holds,
    top_conjuncts,
    unshadowed,
)
from common.ppddl import model as m


def leaf_effects(effect: m.Effect) -> Iterator[m.AddEffect | m.DeleteEffect | m.NumericEffect]:
    """The atomic effects anywhere in an effect tree, whatever their conditions or probabilities."""
    if isinstance(effect, (m.AddEffect, m.DeleteEffect, m.NumericEffect)):
        yield effect
    elif isinstance(effect, m.AndEffect):
        for part in effect.parts:
            yield from leaf_effects(part)
    elif isinstance(effect, (m.WhenEffect, m.ForallEffect)):
        yield from leaf_effects(effect.body)
    elif isinstance(effect, m.ProbabilisticEffect):
        for _, body in effect.branches:
            yield from leaf_effects(body)


def has_adds(effect: m.Effect) -> bool:
    return any(isinstance(e, m.AddEffect) for e in leaf_effects(effect))


def relaxed_adds(effect: m.Effect, binding: dict[str, str], ctx: GroundingContext,
                  free: FreeDomains | None = None, out: list[AtomKey] | None = None) -> list[AtomKey]:
    """The atoms ``effect`` may add under ``binding``, for every value of the ``free`` parameters
    (appended to ``out``, which is returned)."""
    if out is None:
        out = []
    if isinstance(effect, m.AddEffect):
        atom = effect.atom
        if free and not free.keys().isdisjoint(atom.args):
            out.extend(free_atoms(atom, binding, ctx, free))
        else:
            out.append((atom.predicate, tuple([binding.get(a, a) for a in atom.args])))
    elif isinstance(effect, m.AndEffect):
        for part in effect.parts:
            relaxed_adds(part, binding, ctx, free, out)
    elif isinstance(effect, m.WhenEffect):
        if all(static_holds(lit, binding, ctx) for lit in top_conjuncts(effect.condition) if is_static_literal(lit, ctx)):
            relaxed_adds(effect.body, binding, ctx, free, out)
    elif isinstance(effect, m.ForallEffect):
        if has_adds(effect.body):
            inner_free = unshadowed(free, effect.variables)
            for inner in expand_bindings(effect.variables, binding, ctx):
                relaxed_adds(effect.body, inner, ctx, inner_free, out)
    elif isinstance(effect, m.ProbabilisticEffect):
        for p, body in effect.branches:
            if p > 0:
                relaxed_adds(body, binding, ctx, free, out)
    return out


@dataclass(frozen=True)
class AddTemplate:
    """An add effect of a schema, flattened out of its effect tree: the atom and the static literals
    of the ``when`` conditions above it (it can only happen where they hold)."""

    atom: m.Atom
    guards: tuple[StaticCheck, ...]
    free: bool  # mentions an effect-only parameter
    key: Keyer  # the ground atom, from a binding of its variables (when not free)


def add_templates(effect: m.Effect, ctx: GroundingContext, free: frozenset[str], guards: tuple[StaticCheck, ...] = (),
                   out: list[AddTemplate] | None = None) -> list[AddTemplate] | None:
    """The add effects of ``effect`` as templates, or None when it has a ``forall`` with adds
    (then ``relaxed_adds`` walks the tree, cutting each quantifier's bindings by its guards)."""
    if out is None:
        out = []
    if isinstance(effect, m.AddEffect):
        atom = effect.atom
        out.append(AddTemplate(atom, guards, not free.isdisjoint(atom.args), keyer(atom.predicate, atom.args)))
    elif isinstance(effect, m.AndEffect):
        for part in effect.parts:
            if add_templates(part, ctx, free, guards, out) is None:
                return None
    elif isinstance(effect, m.WhenEffect):
        static = tuple(static_check(lit) for lit in top_conjuncts(effect.condition) if is_static_literal(lit, ctx))
        return add_templates(effect.body, ctx, free, guards + static, out)
    elif isinstance(effect, m.ForallEffect):
        if has_adds(effect.body):
            return None
    elif isinstance(effect, m.ProbabilisticEffect):
        for p, body in effect.branches:
            if p > 0 and add_templates(body, ctx, free, guards, out) is None:
                return None
    return out


def template_adds(templates: list[AddTemplate], binding: dict[str, str], ctx: GroundingContext,
                   free: FreeDomains | None, shared: list[list[AtomKey]]) -> list[AtomKey]:
    """What ``relaxed_adds`` returns, from the schema's add templates; the atoms of a template with
    effect-only variables go to ``shared`` instead, as one cached list (the same for many bindings)."""
    out: list[AtomKey] = []
    static_true = ctx.static_true
    for t in templates:
        if t.guards and not checks_hold(t.guards, binding, static_true):
            continue
        if t.free:
            shared.append(free_atoms(t.atom, binding, ctx, free))
        else:
            out.append(t.key(binding))
    return out


def relaxed_reachable(candidates: list[tuple[list[AtomKey], list[AtomKey], list[list[AtomKey]]]],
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
