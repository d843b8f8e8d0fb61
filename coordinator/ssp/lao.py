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
goal among them, whose P backs up to itself. When a pass expands no tip, ``traps`` collapses the
closed goal-free components of the greedy graph for the P part of the backup (FRET-π).

Solved labels (as AO* and LRTDP have): a node is *solved* once its greedy action's successors
all are (goals and dead ends are). Its value is then exact: that action's Q is exact, every other
Q is optimistic, and the greedy action beat them. Solved nodes are never entered or backed up
again, by this solve or a later one, so a pass walks only the unsettled part of the greedy graph.
Nodes on a cycle never get a label (a successor is still open when the node is backed up), so the
cyclic part converges as before. Under a horizon the graph is acyclic, and a pass also goes on
below a tip it has just expanded, and below a node whose greedy action its backup switched
(backing it up again afterwards), instead of waiting for the next pass: the first pass leaves
the greedy graph expanded and its values consistent, and the second finds nothing to change.
Not without a horizon: a node's C grows while it sits in a trap not yet collapsed, and settling
its P early, before the trap is found, can leave such an overgrown C standing off the greedy
graph, no longer optimistic.

The nodes, their values and transitions live in ``graph.SearchGraph`` (dense ids, flat lists).
"""

from __future__ import annotations

import gc
import time
from collections.abc import Hashable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from common.grounding import GroundTask
from coordinator.ssp.graph import SearchGraph, Transition
from coordinator.ssp.heuristics import INFINITY
from coordinator.ssp.traps import TIE, Traps

EPSILON = 1e-10  # convergence: largest change of a value in a pass
TIME_CHECK = 4096  # expansions between two looks at the clock within a pass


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
    passes: int = 0  # depth-first passes over the greedy graph (the solve's iterations)

    @property
    def policy_size(self) -> int:
        return len(self.policy)

    def action_for(self, state: int, steps_left: int | None = None) -> int | None:
        """The policy's action in ``state`` (with ``steps_left`` when solved with a horizon), or None
        where it stops: goal, dead end, horizon used up, or a state off the solution graph."""
        return self.policy.get(state if self.horizon is None else (state, steps_left))


def greedy(transitions: tuple[Transition, ...], P: list[float],
           C: list[float]) -> tuple[int, float, float]:
    """The index of the best of ``transitions`` under the values ``P`` and ``C`` (the higher P,
    within :data:`~coordinator.ssp.traps.TIE`, then the lower C) and its Q, ``(P, C)``;
    ``(-1, -1.0, inf)`` without a transition."""
    best, bp, bc = -1, -1.0, INFINITY
    k = 0
    for cost, succ, _ in transitions:
        qp = 0.0
        qc = cost
        for p, child in succ:
            qp += p * P[child]
            qc += p * C[child]
        if qp > bp + TIE or (qp >= bp - TIE and qc < bc):
            best, bp, bc = k, qp, qc
        k += 1
    return best, bp, bc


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
        self.graph = SearchGraph(task, horizon, heuristic)
        self.traps = Traps(self.graph)
        self._stamp = 0  # the last traversal's mark (see SearchGraph.mark)

    @property
    def expanded(self) -> int:
        return self.graph.expanded

    def root_node(self, state: int) -> Hashable:
        return state if self.horizon is None else (state, self.horizon)

    # ----------------------------------------------------------------- backups
    def _backup(self, i: int) -> tuple[float, float, bool]:
        """Bellman backup of one expanded node; returns the changes of its P and C, and whether
        its greedy action changed."""
        g = self.graph
        P, C = g.P, g.C
        old_p = P[i]  # read first: a collapsed set writes its P into every member below
        best, bp, bc = greedy(g.transitions[i], P, C)
        group = self.traps.collapsed.get(i)
        if group is not None:
            bp = self.traps.exit_p(group)
            for member in group:
                P[member] = bp
        if bp <= TIE:  # no way to the goal: a dead end, execution stops here
            bp, bc, best = 0.0, 0.0, -1
        old_c = C[i]
        changes = (abs(bp - old_p), abs(bc - old_c) if bc < INFINITY and old_c < INFINITY else 0.0,
                   best != g.best[i])
        P[i], C[i], g.best[i] = bp, bc, best
        return changes

    # ----------------------------------------------------------------- search
    def solve(self, state: int, max_time: float = INFINITY) -> SolveResult:
        """Solve from ``state`` (see the module docstring for the objective)."""
        with _no_cycle_collection():
            return self._solve(state, max_time)

    def _solve(self, state: int, max_time: float) -> SolveResult:
        start = time.perf_counter()
        deadline = start + max_time
        expanded_before = self.expanded
        root = self.graph.node(self.root_node(state))
        passes = 0
        while True:
            tips, p_residual, c_residual, switched = self._pass(root, deadline)
            passes += 1
            if tips == 0 and p_residual < EPSILON:
                # Probabilities have settled. Costs keep growing inside traps; collapse them.
                # A pass that switched no action (nor a set's exit) visited every successor the
                # final greedy graph has, so with no tip expanded none is left in it: converged
                # when a pass changes neither values nor actions.
                if not self._eliminate_traps(root) and c_residual < EPSILON and not switched:
                    break
            if time.perf_counter() > deadline:
                raise SolverTimeout(f"no convergence within {max_time:g} s")
        g = self.graph
        return SolveResult(g.keys[root], g.P[root], g.C[root], self.greedy_policy(g.keys[root]),
                           self.expanded - expanded_before, time.perf_counter() - start, self.horizon,
                           passes)

    def _next_stamp(self) -> int:
        self._stamp += 1
        return self._stamp

    def _pass(self, root: int, deadline: float) -> tuple[int, float, float, bool]:
        """One iLAO* pass: depth-first over the greedy graph, expanding tips, backing up in post-order.

        Returns the number of tips expanded, the largest changes of P and of C, and whether a
        greedy action (or a collapsed set's best exit) changed. The residuals and the solved
        label (module docstring) are written out here (they are what a pass mostly does);
        ``_backup`` does the same backup for a fresh tip and a collapsed set's member.
        """
        g = self.graph
        P, C, BEST, TRANSITIONS, TERMINAL, mark = g.P, g.C, g.best, g.transitions, g.terminal, g.mark
        SOLVED = g.solved
        collapsed = self.traps.collapsed
        stamp = self._next_stamp()
        mark[root] = stamp
        stack = [root]  # ~i (negative) marks the post-order visit of node i
        push, pop = stack.append, stack.pop
        tips = 0
        p_residual = c_residual = 0.0
        switched = False
        deep = self.horizon is not None  # acyclic: a fresh tip's greedy children in this pass too
        while stack:
            i = pop()
            if i < 0:
                i = ~i
                if collapsed and i in collapsed:
                    dp, dc, changed = self._backup(i)
                    p_residual, c_residual = max(p_residual, dp), max(c_residual, dc)
                    # The set's best exit may have moved with the values below it: a pass that
                    # did not visit what lies beyond the new one is not the last.
                    switched = switched or changed or any(
                        mark[child] != stamp
                        for child in self.traps.best_exit_successors(collapsed[i]))
                    continue
                best, bp, bc = greedy(TRANSITIONS[i], P, C)
                if bp <= TIE:
                    bp, bc, best = 0.0, 0.0, -1
                d = bp - P[i]
                if d < 0.0:
                    d = -d
                if d > p_residual:
                    p_residual = d
                old_c = C[i]
                if bc < INFINITY and old_c < INFINITY:
                    d = bc - old_c
                    if d < 0.0:
                        d = -d
                    if d > c_residual:
                        c_residual = d
                P[i] = bp
                C[i] = bc
                if best != BEST[i]:
                    switched = True
                    BEST[i] = best
                    if deep and best >= 0:
                        # Acyclic: the new greedy action's successors this pass has not
                        # visited are visited now, and this node backed up again after them.
                        fresh = [child for _, child in TRANSITIONS[i][best][1]
                                 if mark[child] != stamp]
                        if fresh:
                            push(~i)
                            for child in fresh:
                                mark[child] = stamp
                                push(child)
                            continue
                if best < 0:
                    SOLVED[i] = True
                else:
                    for _, child in TRANSITIONS[i][best][1]:
                        if not SOLVED[child]:
                            break
                    else:
                        SOLVED[i] = True
                continue
            if SOLVED[i]:
                continue
            transitions = TRANSITIONS[i]
            if transitions is None:
                g.expand(i)
                tips += 1
                if TERMINAL[i]:
                    continue
                self._backup(i)
                if tips % TIME_CHECK == 0 and time.perf_counter() > deadline:
                    raise SolverTimeout("time budget used up while expanding")
                if not deep:
                    continue
                transitions = TRANSITIONS[i]
            push(~i)
            best = BEST[i]
            if best >= 0:
                for _, child in transitions[best][1]:
                    if mark[child] != stamp:
                        mark[child] = stamp
                        push(child)
            if collapsed and i in collapsed:
                for child in self.traps.extra_children(i, collapsed[i]):
                    if mark[child] != stamp:
                        mark[child] = stamp
                        stack.append(child)
        return tips, p_residual, c_residual, switched

    def greedy_policy(self, root: Hashable) -> dict[Hashable, int]:
        """The greedy solution graph from node ``root``: node -> action index. Members of a
        collapsed set act by the set's leaving policy (``Traps.leaving_policy``), not by their
        greedy actions, which may stay in the set forever."""
        g = self.graph
        collapsed = self.traps.collapsed
        leaving: dict[frozenset[int], dict[int, int]] = {}
        policy: dict[Hashable, int] = {}
        start = g.ids[root]
        stack = [start]
        seen = {start}
        while stack:
            i = stack.pop()
            if g.terminal[i] or g.best[i] < 0 or g.transitions[i] is None:
                continue
            best = g.best[i]
            group = collapsed.get(i)
            if group is not None:
                if group not in leaving:
                    leaving[group] = self.traps.leaving_policy(group)
                best = leaving[group].get(i, best)
            _, succ, action = g.transitions[i][best]
            policy[g.keys[i]] = action
            for _, child in succ:
                if child not in seen:
                    seen.add(child)
                    stack.append(child)
        return policy

    def _eliminate_traps(self, root: int) -> bool:
        """Collapse closed, goal-free SCCs of the greedy graph; True when one was new."""
        if self.horizon is not None:
            return False  # (state, steps left) graphs are acyclic: no traps
        return self.traps.eliminate(root)


@contextmanager
def _no_cycle_collection() -> Iterator[None]:
    """Python's cycle collector paused: a solve makes tens of thousands of tuples that all stay
    in the graph, and the collections they set off, each walking the whole growing graph, took a
    third of a solve's time. Reference counting still frees everything else; the collector
    resumes after, unless another solve or the caller had paused it."""
    paused = gc.isenabled()
    if paused:
        gc.disable()
    try:
        yield
    finally:
        if paused:
            gc.enable()


def solve(task: GroundTask, state: int | None = None, horizon: int | None = None,
          heuristic: str = "hmax", max_time: float = INFINITY) -> SolveResult:
    """Solve ``task`` from ``state`` (default: its initial state) with a fresh solver."""
    solver = LAOStar(task, horizon=horizon, heuristic=heuristic)
    return solver.solve(task.init if state is None else state, max_time=max_time)
