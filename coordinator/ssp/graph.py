"""The solver's explicit graph: nodes numbered densely, their values and transitions in flat lists.

Why flat lists: a search pass touches every node of the greedy graph, and reading ``P[i]`` from a
list by a small int is cheaper than hashing a state and reading attributes of a node object.
A node is a state (an ``int``) without a horizon and a ``(state, steps_left)`` pair with one; the
key is hashed once, when the node is made, and transitions name their successors by id.

A transition is ``(cost, successors, action)`` with ``successors`` a tuple of
``(probability, node id)`` pairs, the successor states distinct.
"""

from __future__ import annotations

from collections.abc import Hashable

from common.grounding import GroundTask
from coordinator.ssp.heuristics import INFINITY, HMax

Transition = tuple[float, tuple[tuple[float, int], ...], int]


class SearchGraph:
    """Nodes of one task and horizon mode: ``P``, ``C``, ``best``, ``transitions``, ``terminal``.

    A fresh node starts at ``(0, 0)`` and terminal when the goal is out of reach (by the heuristic,
    or the horizon is used up), at ``(1, 0)`` on a goal, else at ``(1, h)``; ``transitions[i]`` is
    ``None`` until the node is expanded.
    """

    def __init__(self, task: GroundTask, horizon: int | None, heuristic: str) -> None:
        if heuristic not in ("hmax", "zero"):
            raise ValueError(f"unknown heuristic '{heuristic}' (hmax or zero)")
        self.task = task
        self.horizon = horizon
        self.ids: dict[Hashable, int] = {}
        self.keys: list[Hashable] = []
        self.states: list[int] = []
        self.lefts: list[int | None] = []
        self.P: list[float] = []
        self.C: list[float] = []
        self.best: list[int] = []  # index into transitions, -1 when none
        self.transitions: list[tuple[Transition, ...] | None] = []
        self.terminal: list[bool] = []
        self.goal: list[bool] = []
        self.solved: list[bool] = []  # the value is exact and final (lao.py's labels)
        self.mark: list[int] = []  # scratch for traversals: the stamp of the last one that saw it
        self.expanded = 0
        self._hmax = HMax(task) if heuristic == "hmax" else None
        self._h_cache: dict[int, tuple[float, float]] = {}
        self._moves: dict[int, list[tuple[float, list[tuple[int, float]], int]]] = {}

    def __len__(self) -> int:
        return len(self.keys)

    def node(self, key: Hashable) -> int:
        """The id of the node ``key``, made (with its heuristic value) on first use."""
        i = self.ids.get(key)
        if i is not None:
            return i
        if self.horizon is None:
            state, left = key, None
        else:
            state, left = key
        return self._add(key, state, left)

    def _add(self, key: Hashable, state: int, left: int | None) -> int:
        i = len(self.keys)
        self.ids[key] = i
        self.keys.append(key)
        self.states.append(state)
        self.lefts.append(left)
        self.transitions.append(None)
        self.best.append(-1)
        self.mark.append(0)
        task = self.task
        if task.is_goal(state):
            p, c, terminal, goal = 1.0, 0.0, True, True
        elif left == 0:
            p, c, terminal, goal = 0.0, 0.0, True, False
        else:
            steps, cost = self.state_h(state)
            if steps == INFINITY or (left is not None and steps > left):
                p, c, terminal, goal = 0.0, 0.0, True, False
            else:
                p, c, terminal, goal = 1.0, cost, False, False
        self.P.append(p)
        self.C.append(c)
        self.terminal.append(terminal)
        self.solved.append(terminal)
        self.goal.append(goal)
        return i

    def state_h(self, state: int) -> tuple[float, float]:
        """(h-max steps, h-max cost) of a state, cached."""
        cached = self._h_cache.get(state)
        if cached is None:
            if self._hmax is None:
                reachable = self.task.applicable(state) or self.task.is_goal(state)
                cached = (0.0, 0.0) if reachable else (INFINITY, INFINITY)
            else:
                # Reachability comes from the step count, never from the cost: costs as large
                # as 1e308 add up to infinity in floats without the goal being out of reach.
                steps = self._hmax.steps(state)
                unit = self._hmax.unit_cost
                if steps == INFINITY:
                    cost = INFINITY
                elif unit is not None:
                    cost = steps * unit
                else:
                    cost = self._hmax(state)
                cached = (steps, cost)
            self._h_cache[state] = cached
        return cached

    def _moves_of(self, state: int, timed: bool) -> list[tuple[float, list[tuple[int, float]], int]]:
        """``(cost, [(successor state, probability)], action)`` for the actions applicable in
        ``state``, the successors distinct; without a horizon, not the actions that surely
        leave the state as it is (see :meth:`expand`)."""
        task = self.task
        uses_costs = task.uses_costs
        moves = []
        for action in task.applicable(state):
            successors: dict[int, float] = {}
            cost = 0.0
            for o in task.outcomes(action, state):
                nxt = (state & ~o.delete) | o.add
                successors[nxt] = successors.get(nxt, 0.0) + o.probability
                cost += o.probability * o.cost
            if not timed and len(successors) == 1 and state in successors:
                continue  # it surely leaves the state as it is: no policy needs it
            moves.append((cost if uses_costs else 1.0, list(successors.items()), action))
        return moves

    def expand(self, i: int) -> None:
        """Generate the transitions of node ``i`` (and its new successors); a node without
        applicable actions becomes terminal at ``(0, 0)``. An action that surely leaves the
        state as it is (without a horizon) is left out: it reaches no goal and saves no cost,
        but kept it would hold the state's optimistic values up by itself, P backing up to P
        and, when it is free, C to C (a trap of one state that only the trap elimination would
        catch, and then with a C no policy pays)."""
        state, left = self.states[i], self.lefts[i]
        ids = self.ids
        timed = left is not None
        child_left = left - 1 if timed else None
        moves = self._moves.get(state) if timed else None
        if moves is None:
            moves = self._moves_of(state, timed)
            if timed:  # the same state comes back with other steps left
                self._moves[state] = moves
        transitions = []
        for cost, successors, action in moves:
            succ = []
            for nxt, p in successors:
                key = (nxt, child_left) if timed else nxt
                child = ids.get(key)
                if child is None:
                    child = self._add(key, nxt, child_left)
                succ.append((p, child))
            transitions.append((cost, tuple(succ), action))
        self.transitions[i] = tuple(transitions)
        self.expanded += 1
        if not transitions:
            self.terminal[i] = self.solved[i] = True
            self.P[i], self.C[i], self.best[i] = 0.0, 0.0, -1

    def q(self, transition: Transition) -> tuple[float, float]:
        """The (P, C) of taking ``transition`` with the current values of its successors."""
        cost, succ, _ = transition
        P, C = self.P, self.C
        qp = 0.0
        qc = cost
        for p, child in succ:
            qp += p * P[child]
            qc += p * C[child]
        return qp, qc
