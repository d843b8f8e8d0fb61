"""Pairing a ground action's PPDDL outcomes with the outcomes its refiner names.

The solver sees a ground action as a distribution over abstract successor states; a refiner
names the outcomes it produces concrete successors for (``ok`` and ``crushed`` for a pick of a
delicate can) with probabilities and abstract effects. :func:`match_outcomes` checks that the two
agree in a given abstract state and gives each named outcome its abstract successor, so a
refined edge's children carry both the refiner's concrete state and the solver's abstract one.

The rule (the domain contract of ``domains.registry``): a named outcome's successor is its
effect applied to the state (deletes first, then adds); named outcomes with the same successor
share that PPDDL successor, whose probability must be the sum of theirs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from common.grounding import GroundTask, parse_atom
from common.refinement import GroundOutcome

PROBABILITY_TOL = 1e-9


class OutcomeMismatch(ValueError):
    """A domain's named outcomes do not agree with its PPDDL (a bug in the domain)."""


@dataclass(frozen=True)
class MatchedOutcome:
    """A named outcome with its probability and the abstract successor state it leads to."""

    name: str
    probability: float
    successor: int


def effect_masks(task: GroundTask, outcome: GroundOutcome) -> tuple[int, int]:
    """``(add, delete)`` bit masks of a named outcome's effect over the task's fluents.

    Deleted atoms the task does not know are ignored (they are never true); an added atom it does
    not know is :class:`OutcomeMismatch`.
    """
    add = delete = 0
    for atom in outcome.effect.delete:
        index = task.atom_index.get(parse_atom(atom))
        if index is not None:
            delete |= 1 << index
    for atom in outcome.effect.add:
        index = task.atom_index.get(parse_atom(atom))
        if index is None:
            raise OutcomeMismatch(
                f"outcome {outcome.name!r} adds {atom}, which is not a fluent of the PPDDL task"
            )
        add |= 1 << index
    return add, delete


def match_outcomes(
    task: GroundTask, state: int, action: int, named: Sequence[GroundOutcome]
) -> tuple[MatchedOutcome, ...]:
    """The named outcomes of ``action`` in ``state``, each with its abstract successor.

    Raises :class:`OutcomeMismatch` (naming the action, the outcomes and the successors) unless
    the named outcomes' successors and probabilities are exactly the PPDDL distribution.
    """
    matched = []
    for outcome in named:
        add, delete = effect_masks(task, outcome)
        matched.append(MatchedOutcome(outcome.name, outcome.probability, (state & ~delete) | add))
    predicted: dict[int, float] = {}
    for m in matched:
        predicted[m.successor] = predicted.get(m.successor, 0.0) + m.probability
    actual = {s: p for p, s in task.transition(action, state).successors}
    agree = predicted.keys() == actual.keys() and all(
        math.isclose(predicted[s], actual[s], abs_tol=PROBABILITY_TOL) for s in actual
    )
    if not agree:
        name = task.actions[action].name

        def show(dist: dict[int, float]) -> str:
            return "; ".join(
                f"{p:g}: +{sorted(set(task.atoms_of(s)) - set(task.atoms_of(state)))} "
                f"-{sorted(set(task.atoms_of(state)) - set(task.atoms_of(s)))}"
                for s, p in dist.items()
            )

        raise OutcomeMismatch(
            f"{name}: the refiner's outcomes {[m.name for m in matched]} give {show(predicted)}, "
            f"the PPDDL gives {show(actual)}"
        )
    return tuple(matched)
