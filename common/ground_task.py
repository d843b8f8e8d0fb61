"""A grounded task: bit-set states, the applicable actions of a state (indexed by an anchor atom
of each precondition), and outcome distributions, with effects compiled on first use (see
:mod:`common.grounding`)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

from common import conditions as c
from common.bitset import bits
from common.effects import GroundEffect, Outcome, condition_atoms, outcome_distribution
from common.ground_actions import (
    AtomKey,
    GroundAction,
    GroundActions,
    GroundingError,
    Transition,
    atom_name,
    parse_atom,
)
from common.ground_compile import GroundingContext, compile_effect
from common.ppddl import model as m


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
    _ctx: GroundingContext = field(repr=False)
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
            effect = compile_effect(schema.effect, binding, self._ctx)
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
                effect = compile_effect(family.schema.action.effect, family.binding, self._ctx,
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
