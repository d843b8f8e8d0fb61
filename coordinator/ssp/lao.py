"""The SSP solver: improved LAO* over lexicographic values, with trap elimination.

Objective (what ``goal_probability`` and ``expected_cost`` mean): first maximise the probability of
reaching the goal — within ``horizon`` actions when one is given, then the policy is
non-stationary and a node is a (state, steps left) pair — and among the policies attaining it,
minimise the expected cost accumulated until execution stops. Execution stops at a goal, at a dead
end (no way left to reach the goal, within the remaining horizon if any) and when the horizon is
used up; nothing is charged after that.

Why iLAO*: it searches only the states the current best partial policy reaches from the start,
expands every tip of that policy in one depth-first pass and backs up in post-order, so it is
cheap per expansion, and a solve from a new start state (the coordinator replans from mid-tree
states) reuses every value already computed: values stay valid because the MDP does not change.

Values are pairs ``(P, C)`` ordered by higher P, then lower C. A fresh node starts at ``(0, 0)``
when h-max says the goal is unreachable (exact), else at ``(1, h-max)``: optimistic in that order
(if the true P is 1 then the true C is at least h-max), which keeps the search admissible.

Optimistic P values get stuck in *traps*: sets of states the greedy policy never leaves, with no
goal among them, whose P backs up to itself. Following FRET-π (Kolobov et al. 2011; Steinmetz et
al. 2016), when a pass expands no tip we look for strongly connected components of the greedy
graph that are closed under the greedy actions and hold no goal; such a set is an end component,
all its states share one optimal P, and that P is the best over the actions leaving the set, so we
collapse it for the P part of the backup. C is never collapsed: within a set, moving to the
state with the best exit costs what it costs, and the C part of the backup pays for it.
"""

from __future__ import annotations

import time
from collections.abc import Hashable
from dataclasses import dataclass

from common.grounding import GroundTask
from coordinator.ssp.heuristics import INFINITY, HMax

TIE = 1e-9  # goal probabilities closer than this count as equal when comparing actions
EPSILON = 1e-10  # convergence: largest change of a value in a pass


class SolverTimeout(Exception):
    """The solver ran out of its time budget before converging."""


@dataclass
class SolveResult:
    """What a solve from one start node found.

    ``policy`` maps every non-terminal node of the greedy solution graph to its action index; a
    node is a state (an ``int``) without a horizon, and a ``(state, steps_left)`` pair with one.
    """

    root: Hashable
    goal_probability: float
    expected_cost: float
    policy: dict[Hashable, int]
    states_expanded: int
    time_s: float
    horizon: int | None

    @property
    def policy_size(self) -> int:
        return len(self.policy)

    def action_for(self, state: int, steps_left: int | None = None) -> int | None:
        """The policy's action in ``state`` (with ``steps_left`` when solved with a horizon), or None
        where it stops: goal, dead end, horizon used up, or a state off the solution graph."""
        return self.policy.get(state if self.horizon is None else (state, steps_left))


@dataclass
class _Node:
    __slots__ = ("best", "c", "goal", "p", "terminal", "transitions")
    p: float
    c: float
    transitions: list[tuple[float, list[tuple[float, Hashable]], int]] | None
    best: int  # index into transitions, -1 when none
    terminal: bool
    goal: bool


class LAOStar:
    """A solver bound to one ground task and one horizon mode; reuses its tables across solves.

    ``horizon=None`` solves the unbounded (indefinite-horizon) problem; an integer solves the
    finite-horizon one. ``solve(state)`` may be called for any state of the task, including states
    with facts added by the caller.
    """

    def __init__(self, task: GroundTask, horizon: int | None = None, heuristic: str = "hmax") -> None:
        if horizon is not None and horizon < 0:
            raise ValueError("horizon must be >= 0")
        self.task = task
        self.horizon = horizon
        self.nodes: dict[Hashable, _Node] = {}
        self.expanded = 0
        self._hmax = HMax(task) if heuristic == "hmax" else None
        if heuristic not in ("hmax", "zero"):
            raise ValueError(f"unknown heuristic '{heuristic}' (hmax or zero)")
        self._h_cache: dict[int, tuple[float, float]] = {}
        # FRET-π: node -> frozenset of the collapsed set it belongs to, and that set's exits.
        self._collapsed: dict[Hashable, frozenset] = {}
        self._exits: dict[frozenset, list[tuple[Hashable, int]]] = {}

    # ----------------------------------------------------------------- nodes
    def root_node(self, state: int) -> Hashable:
        return state if self.horizon is None else (state, self.horizon)

    def _state_h(self, state: int) -> tuple[float, float]:
        """(h-max steps, h-max cost) of a state, cached."""
        cached = self._h_cache.get(state)
        if cached is None:
            if self._hmax is None:
                cached = (0.0, 0.0) if self.task.applicable(state) or self.task.is_goal(state) else (INFINITY, INFINITY)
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

    def _node(self, key: Hashable) -> _Node:
        node = self.nodes.get(key)
        if node is not None:
            return node
        if self.horizon is None:
            state, left = key, None
        else:
            state, left = key
        if self.task.is_goal(state):
            node = _Node(1.0, 0.0, None, -1, True, True)
        elif left == 0:
            node = _Node(0.0, 0.0, None, -1, True, False)
        else:
            steps, cost = self._state_h(state)
            if steps == INFINITY or (left is not None and steps > left):
                node = _Node(0.0, 0.0, None, -1, True, False)
            else:
                node = _Node(1.0, cost, None, -1, False, False)
        self.nodes[key] = node
        return node

    def _expand(self, key: Hashable, node: _Node) -> None:
        if self.horizon is None:
            state, child_left = key, None
        else:
            state, left = key
            child_left = left - 1
        transitions = []
        for t in self.task.transitions(state):
            if child_left is None:
                succ = [(p, s) for p, s in t.successors]
            else:
                succ = [(p, (s, child_left)) for p, s in t.successors]
            for _, child in succ:
                self._node(child)
            transitions.append((t.cost, succ, t.action))
        node.transitions = transitions
        self.expanded += 1
        if not transitions:
            node.terminal = True
            node.p, node.c, node.best = 0.0, 0.0, -1

    # ----------------------------------------------------------------- backups
    def _q(self, transition: tuple[float, list[tuple[float, Hashable]], int]) -> tuple[float, float]:
        cost, succ, _ = transition
        nodes = self.nodes
        qp = 0.0
        qc = cost
        for p, child in succ:
            n = nodes[child]
            qp += p * n.p
            qc += p * n.c
        return qp, qc

    def _backup(self, key: Hashable, node: _Node) -> tuple[float, float, bool]:
        """Bellman backup of one expanded node; returns the changes of its P and C, and whether
        its greedy action changed."""
        old_p = node.p  # read first: a collapsed set writes its P into every member below
        best, bp, bc = -1, -1.0, INFINITY
        for i, t in enumerate(node.transitions):
            qp, qc = self._q(t)
            if qp > bp + TIE or (qp >= bp - TIE and qc < bc):
                best, bp, bc = i, qp, qc
        group = self._collapsed.get(key)
        if group is not None:
            bp = max((self._q(self.nodes[m].transitions[i])[0] for m, i in self._exits[group]), default=0.0)
            for member in group:
                self.nodes[member].p = bp
        if bp <= TIE:  # no way to the goal: a dead end, execution stops here
            bp, bc, best = 0.0, 0.0, -1
        changes = (abs(bp - old_p), abs(bc - node.c) if bc < INFINITY and node.c < INFINITY else 0.0,
                   best != node.best)
        node.p, node.c, node.best = bp, bc, best
        return changes

    # ----------------------------------------------------------------- search
    def solve(self, state: int, max_time: float = INFINITY) -> SolveResult:
        """Solve from ``state`` (see the module docstring for the objective)."""
        start = time.perf_counter()
        deadline = start + max_time
        expanded_before = self.expanded
        root = self.root_node(state)
        self._node(root)
        while True:
            tips, p_residual, c_residual, switched = self._pass(root, deadline)
            # A pass follows the greedy graph as its backups change it, so a pass that expanded
            # nothing may still leave a tip in the final graph: look again before stopping.
            if tips == 0 and p_residual < EPSILON and not self._has_tips(root):
                # Probabilities have settled. Costs keep growing inside traps; collapse them.
                # An action switch between equal values can bring unvisited nodes into the greedy
                # graph: converged only when a pass changes neither values nor actions.
                if not self._eliminate_traps(root) and c_residual < EPSILON and not switched:
                    break
            if time.perf_counter() > deadline:
                raise SolverTimeout(f"no convergence within {max_time:g} s")
        node = self.nodes[root]
        return SolveResult(root, node.p, node.c, self.greedy_policy(root), self.expanded - expanded_before,
                           time.perf_counter() - start, self.horizon)

    def _pass(self, root: Hashable, deadline: float) -> tuple[int, float, float, bool]:
        """One iLAO* pass: depth-first over the greedy graph, expanding tips, backing up in post-order.

        Returns the number of tips expanded, the largest changes of P and of C, and whether a
        greedy action changed.
        """
        nodes = self.nodes
        visited = {root}
        stack: list[tuple[Hashable, bool]] = [(root, False)]
        tips = 0
        p_residual = c_residual = 0.0
        switched = False
        while stack:
            key, done = stack.pop()
            node = nodes[key]
            if done:
                dp, dc, changed = self._backup(key, node)
                p_residual, c_residual = max(p_residual, dp), max(c_residual, dc)
                switched = switched or changed
                continue
            if node.terminal:
                continue
            if node.transitions is None:
                self._expand(key, node)
                tips += 1
                if node.terminal:
                    continue
                self._backup(key, node)
                if tips % 4096 == 0 and time.perf_counter() > deadline:
                    raise SolverTimeout("time budget used up while expanding")
                continue
            stack.append((key, True))
            for child in self._greedy_children(key, node):
                if child not in visited:
                    visited.add(child)
                    stack.append((child, False))
        return tips, p_residual, c_residual, switched

    def _greedy_children(self, key: Hashable, node: _Node) -> list[Hashable]:
        """The successors a pass visits below an expanded node: those of its greedy action and,
        for a member of a collapsed set, the set's other members and its best exit's successors.
        A member's greedy action may stay inside the set (a self-loop, while the set's P is still
        falling towards its best exit's), but the set's value comes from that exit, so what lies
        beyond it must keep being backed up and expanded."""
        children = [] if node.best < 0 else [c for _, c in node.transitions[node.best][1]]
        group = self._collapsed.get(key)
        if group is not None:
            children += [m for m in group if m != key] + self._best_exit_successors(group)
        return children

    def _has_tips(self, root: Hashable) -> bool:
        """Whether the greedy graph from ``root`` reaches a node not yet expanded."""
        stack = [root]
        seen = {root}
        while stack:
            key = stack.pop()
            node = self.nodes[key]
            if node.terminal:
                continue
            if node.transitions is None:
                return True
            for child in self._greedy_children(key, node):
                if child not in seen:
                    seen.add(child)
                    stack.append(child)
        return False

    def greedy_policy(self, root: Hashable) -> dict[Hashable, int]:
        """The greedy solution graph from ``root``: node -> action index."""
        policy: dict[Hashable, int] = {}
        stack = [root]
        seen = {root}
        while stack:
            key = stack.pop()
            node = self.nodes[key]
            if node.terminal or node.best < 0 or node.transitions is None:
                continue
            cost, succ, action = node.transitions[node.best]
            policy[key] = action
            for _, child in succ:
                if child not in seen:
                    seen.add(child)
                    stack.append(child)
        return policy

    # ----------------------------------------------------------------- traps
    def _eliminate_traps(self, root: Hashable) -> bool:
        """Collapse closed, goal-free SCCs of the greedy graph; True when one was new."""
        if self.horizon is not None:
            return False  # (state, steps left) graphs are acyclic: no traps
        graph: dict[Hashable, list[Hashable]] = {}
        stack = [root]
        seen = {root}
        while stack:
            key = stack.pop()
            node = self.nodes[key]
            if node.terminal or node.best < 0:
                graph[key] = []
                continue
            group = self._collapsed.get(key)
            if group is None:
                children = [child for _, child in node.transitions[node.best][1]]
            else:
                # A collapsed set acts as one state whose greedy action is its best exit.
                children = [m for m in group if m != key] + self._best_exit_successors(group)
            graph[key] = children
            for child in children:
                if child not in seen:
                    seen.add(child)
                    stack.append(child)
        changed = False
        for component in _strongly_connected(graph, root):
            members = frozenset(component)
            first = self.nodes[component[0]]
            if first.terminal or first.p <= 0.0:
                continue
            closed = all(child in members for m in component for child in graph[m])
            if len(component) == 1 and component[0] not in graph[component[0]]:
                continue
            if not closed or self._collapsed.get(component[0]) == members:
                continue
            self._collapse(members)
            changed = True
        return changed

    def _best_exit_successors(self, group: frozenset) -> list[Hashable]:
        exits = self._exits[group]
        if not exits:
            return []
        member, index = max(exits, key=lambda e: self._q(self.nodes[e[0]].transitions[e[1]])[0])
        return [child for _, child in self.nodes[member].transitions[index][1]]

    def _collapse(self, members: frozenset) -> None:
        group = set(members)
        for m in members:  # absorb earlier collapsed sets these states belong to
            old = self._collapsed.get(m)
            if old is not None:
                group |= old
        group = frozenset(group)
        exits = []
        for m in group:
            for i, (_, succ, _) in enumerate(self.nodes[m].transitions):
                if any(child not in group for _, child in succ):
                    exits.append((m, i))
        for m in group:
            self._collapsed[m] = group
        self._exits[group] = exits
        best = max((self._q(self.nodes[m].transitions[i])[0] for m, i in exits), default=0.0)
        for m in group:
            node = self.nodes[m]
            node.p = best
            if best <= TIE:
                node.p, node.c, node.best, node.terminal = 0.0, 0.0, -1, True


def _strongly_connected(graph: dict[Hashable, list[Hashable]], root: Hashable) -> list[list[Hashable]]:
    """Tarjan's algorithm, iterative (greedy graphs can be deep)."""
    index: dict[Hashable, int] = {}
    low: dict[Hashable, int] = {}
    on_stack: set[Hashable] = set()
    stack: list[Hashable] = []
    result: list[list[Hashable]] = []
    counter = 0
    work = [(root, 0)]
    while work:
        v, i = work.pop()
        if i == 0:
            index[v] = low[v] = counter
            counter += 1
            stack.append(v)
            on_stack.add(v)
        children = graph.get(v, [])
        recurse = False
        while i < len(children):
            w = children[i]
            i += 1
            if w not in index:
                work.append((v, i))
                work.append((w, 0))
                recurse = True
                break
            if w in on_stack:
                low[v] = min(low[v], index[w])
        if recurse:
            continue
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            result.append(component)
        if work:
            parent = work[-1][0]
            low[parent] = min(low[parent], low[v])
    return result


def solve(task: GroundTask, state: int | None = None, horizon: int | None = None,
          heuristic: str = "hmax", max_time: float = INFINITY) -> SolveResult:
    """Solve ``task`` from ``state`` (default: its initial state) with a fresh solver."""
    solver = LAOStar(task, horizon=horizon, heuristic=heuristic)
    return solver.solve(task.init if state is None else state, max_time=max_time)
