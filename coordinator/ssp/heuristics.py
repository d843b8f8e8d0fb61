"""Admissible heuristics on a ground task: h-max on the all-outcomes determinization.

h-max is the cost of the most expensive goal atom when every outcome of every action may be
chosen and deletes are ignored. It never overestimates the cost of reaching the goal, and when it
is infinite the goal is unreachable: the state is a dead end. The solver takes ``(1, h)`` as the
optimistic value of a state (see ``lao``) and needs both properties.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

from common.bitset import bits
from common.conditions import is_false, relaxed_positive
from common.effects import certain_cost, relaxed_units
from common.grounding import GroundTask

INFINITY = math.inf


@dataclass(frozen=True)
class RelaxedUnit:
    """A determinized, delete-relaxed action: needs ``pre`` (a mask), adds ``add``, costs ``cost``."""

    pre: int
    add: int
    cost: float


def relaxed_units_of(task: GroundTask) -> list[RelaxedUnit]:
    """Every outcome branch of every action as a relaxed unit (compiles all effects).

    A family of actions that differ only in effect-only parameters (see ``common.grounding``)
    counts as one action adding the union of their adds: the same h-max, without the n^4 units of
    rectangle-tireworld's teleport.
    """
    units: dict[tuple[int, int], float] = {}
    for precondition, effect in task.relaxed_actions():
        pre = relaxed_positive(precondition)
        cost = certain_cost(effect) if task.uses_costs else 1.0
        for needs, add in relaxed_units(effect):
            key = (pre | needs, add)
            if key not in units or cost < units[key]:  # an infinite cost is still a way
                units[key] = cost
    return [RelaxedUnit(pre, add, cost) for (pre, add), cost in units.items()]


class HMax:
    """h-max of a task, one call per state.

    With equal action costs it runs in relaxed layers over bit masks (each layer applies every
    unit whose precondition holds), which is exact for h-max and fast in Python; otherwise it runs
    a Dijkstra over atoms.
    """

    def __init__(self, task: GroundTask) -> None:
        self.units = relaxed_units_of(task)
        self.goal = relaxed_positive(task.goal)
        self.unsatisfiable = is_false(task.goal)  # e.g. a goal atom no action can make true
        costs = {u.cost for u in self.units}
        self.unit_cost = costs.pop() if len(costs) == 1 else None
        self._by_atom: dict[int, list[int]] = {}
        self._pre_counts = []
        for i, u in enumerate(self.units):
            pre = bits(u.pre)
            for atom in pre:
                self._by_atom.setdefault(atom, []).append(i)
            self._pre_counts.append(len(pre))
        # For the layers: each unit under one atom of its precondition, the one fewest units need
        # (rectangle-tireworld p15: a teleport needs (dead), as 3,600 others do, and (xpos x), as
        # about 500 do); the adds of units that need nothing, in one mask.
        self._anchored: dict[int, list[tuple[int, int]]] = {}
        self._unconditional = 0
        for u in self.units:
            if u.pre:
                anchor = min(bits(u.pre), key=lambda atom: len(self._by_atom[atom]))
                self._anchored.setdefault(anchor, []).append((u.pre, u.add))
            else:
                self._unconditional |= u.add

    def steps(self, state: int) -> float:
        """h-max with every action costing 1: a lower bound on the number of actions to the goal."""
        if self.unsatisfiable:
            return INFINITY
        return self._layers(state, 1.0)

    def __call__(self, state: int) -> float:
        """h-max with the task's action costs: a lower bound on the cost to the goal."""
        if self.unsatisfiable:
            return INFINITY
        if self.unit_cost is not None:
            return self._layers(state, self.unit_cost)
        return self._dijkstra(state)

    def _layers(self, state: int, cost: float) -> float:
        """Layer k applies every unit whose precondition holds after layer k - 1. A unit is first
        looked at when the atom it is filed under appears, then waits until it applies, so a layer
        only looks at the units of its new atoms and the waiting ones (not at every unit)."""
        goal = self.goal
        reached = state
        if reached & goal == goal:
            return 0.0
        anchored = self._anchored
        new = reached | self._unconditional
        waiting: list[tuple[int, int]] = []
        fresh = state  # atoms whose units have not been looked at yet
        layer = 0
        while True:
            layer += 1
            still = []
            for unit in waiting:
                if reached & unit[0] == unit[0]:
                    new |= unit[1]
                else:
                    still.append(unit)
            while fresh:
                low = fresh & -fresh
                for unit in anchored.get(low.bit_length() - 1, ()):
                    if reached & unit[0] == unit[0]:
                        new |= unit[1]
                    else:
                        still.append(unit)
                fresh ^= low
            if new & goal == goal:
                return layer * cost
            if new == reached:
                return INFINITY
            waiting, fresh, reached = still, new & ~reached, new

    def _dijkstra(self, state: int) -> float:
        goal = self.goal
        if state & goal == goal:
            return 0.0
        dist: dict[int, float] = {}
        heap: list[tuple[float, int]] = []
        heap.extend((0.0, atom) for atom in bits(state))
        remaining = list(self._pre_counts)
        ready = [i for i, n in enumerate(remaining) if n == 0]
        for i in ready:
            for atom in bits(self.units[i].add):
                heap.append((self.units[i].cost, atom))
        heapq.heapify(heap)
        goal_left = goal & ~state
        while heap:
            d, atom = heapq.heappop(heap)
            if atom in dist:
                continue
            dist[atom] = d
            goal_left &= ~(1 << atom)
            if not goal_left:
                return d
            for i in self._by_atom.get(atom, ()):
                remaining[i] -= 1
                if remaining[i] == 0:
                    unit = self.units[i]
                    for added in bits(unit.add):
                        if added not in dist:
                            heapq.heappush(heap, (d + unit.cost, added))
        return INFINITY

