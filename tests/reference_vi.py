"""A slow, independent reference for the SSP objective: value iteration over every reachable state.

Max-probability by value iteration from 0 (which converges to the least fixed point, the true
value, with no trap handling needed), then the minimum expected cost by value iteration from 0
restricted to the max-probability-optimal actions, states with probability 0 being terminal.
Used by the tests only, on small problems.
"""

from __future__ import annotations

from common.grounding import GroundTask


def reachable_states(task: GroundTask, start: int, limit: int = 20_000) -> dict[int, list]:
    """Every state reachable from ``start`` (goal states are absorbing) with its transitions."""
    graph: dict[int, list] = {}
    stack = [start]
    while stack:
        s = stack.pop()
        if s in graph:
            continue
        if task.is_goal(s):
            graph[s] = []
            continue
        graph[s] = task.transitions(s)
        if len(graph) > limit:
            raise RuntimeError("too many states for the reference solver")
        for t in graph[s]:
            for _, nxt in t.successors:
                if nxt not in graph:
                    stack.append(nxt)
    return graph


def reference_values(task: GroundTask, start: int | None = None, tol: float = 1e-11,
                     max_iterations: int = 1_000_000) -> tuple[float, float]:
    """(max goal probability, min expected cost among max-probability policies) from ``start``."""
    start = task.init if start is None else start
    graph = reachable_states(task, start)
    goal = {s for s in graph if task.is_goal(s)}
    P = {s: (1.0 if s in goal else 0.0) for s in graph}
    for _ in range(max_iterations):
        delta = 0.0
        for s, ts in graph.items():
            if s in goal or not ts:
                continue
            best = max(sum(p * P[n] for p, n in t.successors) for t in ts)
            delta = max(delta, best - P[s])
            P[s] = best
        if delta < tol:
            break
    C = {s: 0.0 for s in graph}
    allowed = {}
    for s, ts in graph.items():
        if s in goal or P[s] <= 1e-9:
            continue
        allowed[s] = [t for t in ts if sum(p * P[n] for p, n in t.successors) >= P[s] - 1e-9]
    for _ in range(max_iterations):
        delta = 0.0
        for s, ts in allowed.items():
            best = min(t.cost + sum(p * C[n] for p, n in t.successors) for t in ts)
            delta = max(delta, abs(best - C[s]))
            C[s] = best
        if delta < tol:
            break
    return P[start], C[start]
