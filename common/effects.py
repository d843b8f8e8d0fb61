"""Ground effects and the outcome distribution they induce in a state.

PPDDL semantics, as MDPSim implements them: conditions are evaluated in the state before the
action; independent ``probabilistic`` parts of an ``and`` combine as a product distribution; a
``probabilistic`` whose probabilities sum below 1 does nothing with the remaining mass; within one
outcome an atom both added and deleted ends up true (deletes apply first).
"""

from __future__ import annotations

from dataclasses import dataclass

from common.conditions import Condition, relaxed_positive


@dataclass(frozen=True)
class Change:
    """Atoms set (``add``) and cleared (``delete``), and the ``total-cost`` increase."""

    add: int
    delete: int
    cost: float = 0.0


@dataclass(frozen=True)
class GroundAnd:
    parts: tuple["GroundEffect", ...]


@dataclass(frozen=True)
class GroundWhen:
    condition: Condition
    body: "GroundEffect"


@dataclass(frozen=True)
class GroundProbabilistic:
    """Branches ``(probability, effect)``; the remainder of the mass is the empty change."""

    branches: tuple[tuple[float, "GroundEffect"], ...]


GroundEffect = Change | GroundAnd | GroundWhen | GroundProbabilistic
NOTHING = Change(0, 0, 0.0)


@dataclass(frozen=True)
class Outcome:
    """One way an action can turn out in a given state: probability and the change it makes. The
    successor is ``(state & ~delete) | add`` (deletes first, so an add wins), as
    ``GroundTask.transition`` computes it."""

    probability: float
    add: int
    delete: int
    cost: float


def outcome_distribution(effect: GroundEffect, state: int) -> list[Outcome]:
    """The outcomes of ``effect`` in ``state``, with equal changes merged; probabilities sum to 1."""
    dist = _merge([entry for entry in _distribution(effect, state) if entry[0] > 0.0])
    return [Outcome(p, add, delete, cost) for p, add, delete, cost in dist]


def _distribution(effect: GroundEffect, state: int) -> list[tuple[float, int, int, float]]:
    if isinstance(effect, Change):
        return [(1.0, effect.add, effect.delete, effect.cost)]
    if isinstance(effect, GroundWhen):
        if effect.condition.holds(state):
            return _distribution(effect.body, state)
        return [(1.0, 0, 0, 0.0)]
    if isinstance(effect, GroundProbabilistic):
        result: list[tuple[float, int, int, float]] = []
        rest = 1.0
        for p, body in effect.branches:
            rest -= p
            result.extend((p * q, a, d, c) for q, a, d, c in _distribution(body, state))
        if rest > 1e-12:
            result.append((rest, 0, 0, 0.0))
        return _merge(result)
    # GroundAnd: the product of the parts' distributions.
    combined = [(1.0, 0, 0, 0.0)]
    for part in effect.parts:
        dist = _distribution(part, state)
        if len(dist) == 1:
            q, a, d, c = dist[0]
            combined = [(p, a0 | a, d0 | d, c0 + c) for p, a0, d0, c0 in combined]
        else:
            combined = _merge([(p * q, a0 | a, d0 | d, c0 + c) for p, a0, d0, c0 in combined for q, a, d, c in dist])
    return combined


def _merge(dist: list[tuple[float, int, int, float]]) -> list[tuple[float, int, int, float]]:
    """Merge entries with the same change, so products of many parts stay small."""
    if len(dist) < 2:
        return dist
    merged: dict[tuple[int, int], list[float]] = {}
    for p, a, d, c in dist:
        slot = merged.get((a, d))
        if slot is None:
            merged[(a, d)] = [p, p * c]
        else:
            slot[0] += p
            slot[1] += p * c
    return [(p, a, d, (pc / p) if p > 0 else 0.0) for (a, d), (p, pc) in merged.items()]


def condition_atoms(effect: GroundEffect) -> int:
    """Atoms read by the effect's conditions: the outcome set depends on the state only through them."""
    if isinstance(effect, Change):
        return 0
    if isinstance(effect, GroundWhen):
        return effect.condition.atoms | condition_atoms(effect.body)
    if isinstance(effect, GroundProbabilistic):
        mask = 0
        for _, body in effect.branches:
            mask |= condition_atoms(body)
        return mask
    mask = 0
    for part in effect.parts:
        mask |= condition_atoms(part)
    return mask


def relaxed_units(effect: GroundEffect, needs: int = 0) -> list[tuple[int, int]]:
    """``(atoms the effect's conditions need, atoms added)`` per branch of the effect tree.

    The all-outcomes determinization under delete relaxation: every add that can happen, with the
    positive condition atoms it needs.
    """
    if isinstance(effect, Change):
        return [(needs, effect.add)] if effect.add else []
    if isinstance(effect, GroundWhen):
        return relaxed_units(effect.body, needs | relaxed_positive(effect.condition))
    parts = effect.parts if isinstance(effect, GroundAnd) else tuple(body for _, body in effect.branches)
    units = []
    for part in parts:
        units.extend(relaxed_units(part, needs))
    return units


def certain_cost(effect: GroundEffect) -> float:
    """The ``total-cost`` increase that happens in every outcome: a lower bound of the action's cost."""
    if isinstance(effect, Change):
        return effect.cost
    if isinstance(effect, GroundAnd):
        return sum(certain_cost(p) for p in effect.parts)
    return 0.0
