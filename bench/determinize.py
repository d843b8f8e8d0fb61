"""Determinization baseline: plan for the most likely outcome, replan when execution leaves the
plan (FF-Replan's most-likely determinization), against the SSP policy ``stamp`` refines.

For a domain's abstract model (the instance's PPDDL, grounded as the coordinator grounds it):

- **most-likely replanner**: in every state it plans a cheapest path to the goal in the
  determinization that keeps each action's most likely outcome (uniform-cost search), and takes
  that path's first action; the outcome that really happens is the MDP's. Its probability of
  reaching the goal is computed exactly: the expectation over outcomes, recursively over the
  states it reaches (memoized; a state where it finds no plan is a failure);
- **SSP policy**: LAO* on the MDP itself (:mod:`coordinator.ssp.lao`), its goal probability.

The issue's claim for the dining table: the replanner loads all four items on the tray (the
most likely outcome of an overloaded trip is that nothing falls) and reaches the goal with
probability 0.8^4 = 0.4096; the SSP policy never carries more than two and reaches it surely.

Usage: ``python bench/determinize.py [--domain dining_table] [--problem NAME]``.
"""

from __future__ import annotations

import argparse
import heapq
import itertools
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from coordinator.abstract_model import AbstractModel  # noqa: E402
from coordinator.ssp.lao import LAOStar  # noqa: E402
from domains.registry import get_domain  # noqa: E402

DEFAULT_PROBLEMS = (("dining_table", "dining-table"), ("cluttered_table", "cluttered-15"),
                    ("find_the_can", "find-the-can"), ("keva", "tower-4"))


def most_likely(task, state: int, action: int) -> int:
    """The successor of ``action``'s most likely outcome in ``state`` (ties: the first)."""
    return max(task.transition(action, state).successors, key=lambda ps: ps[0])[1]


def plan(task, start: int, max_states: int = 200_000) -> list[int] | None:
    """A cheapest action sequence from ``start`` to a goal in the most-likely determinization
    (uniform-cost search), or ``None``."""
    tie = itertools.count()
    frontier = [(0.0, next(tie), start, ())]
    best = {start: 0.0}
    while frontier:
        cost, _, state, actions = heapq.heappop(frontier)
        if task.is_goal(state):
            return list(actions)
        if cost > best.get(state, float("inf")) or len(best) > max_states:
            continue
        for action in task.applicable(state):
            step = task.transition(action, state).cost
            nxt = most_likely(task, state, action)
            if cost + step < best.get(nxt, float("inf")):
                best[nxt] = cost + step
                heapq.heappush(frontier, (cost + step, next(tie), nxt, actions + (action,)))
    return None


def replanner_goal_probability(task, start: int) -> tuple[float, list[str]]:
    """The most-likely replanner's exact goal probability, and its plan from ``start``."""
    probability, _, first = replanner_values(task, start)
    return probability, first


def replanner_values(task, start: int) -> tuple[float, float, list[str]]:
    """The most-likely replanner's exact goal probability and expected cost (the cost it pays
    until it reaches the goal or is stuck), and its first plan from ``start``."""
    memo: dict[int, tuple[float, float]] = {}
    first: list[int] = []

    def value(state: int, depth: int = 0) -> tuple[float, float]:
        if task.is_goal(state):
            return 1.0, 0.0
        if state in memo or depth > 200:
            return memo.get(state, (0.0, 0.0))
        memo[state] = (0.0, 0.0)  # a state met again on its own path: no progress
        actions = plan(task, state)
        if not actions:
            return 0.0, 0.0
        if depth == 0:
            first.extend(actions)
        transition = task.transition(actions[0], state)
        goal, cost = 0.0, transition.cost
        for p, nxt in transition.successors:
            g, c = value(nxt, depth + 1)
            goal += p * g
            cost += p * c
        memo[state] = (goal, cost)
        return goal, cost

    probability, cost = value(start)
    return probability, cost, [task.actions[a].name for a in first]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain")
    parser.add_argument("--problem")
    parser.add_argument("--time-limit", type=float, default=120.0)
    args = parser.parse_args(argv)
    rows = [(args.domain, args.problem)] if args.domain else DEFAULT_PROBLEMS
    lines = ["| domain | problem | most-likely replanner: goal probability | SSP policy: goal "
             "probability | replanner's first plan |", "|---|---|---|---|---|"]
    for domain, problem in rows:
        instance = get_domain(domain).build(problem)
        task = AbstractModel(instance).task
        started = time.perf_counter()
        replanned, first = replanner_goal_probability(task, task.init)
        ssp = LAOStar(task).solve(task.init, max_time=args.time_limit).goal_probability
        shown = ", ".join(first[:8]) + (" ..." if len(first) > 8 else "")
        lines.append(f"| {domain} | {instance.name} | {replanned:.4f} | {ssp:.4f} | {shown} |")
        print(lines[-1], f"({time.perf_counter() - started:.1f} s)", flush=True)
    print("\n" + "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
