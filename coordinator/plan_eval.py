"""What an abstract plan promises below a node that is not refined yet: goal probability, RTL path
count, and the RTL path with the largest ``p / c``.

The unrefined part of the policy tree is never stored: below a frontier node it is the plan
unrolled, which :class:`PlanEvaluator` evaluates by dynamic programming over (abstract state,
steps left, depth left), memoised per plan, so the coordinator's state stays linear in what was
refined (the design's section 2), not in the number of RTL paths. The depth bound cuts the
unrolling of plans that may loop (an unbounded-horizon retry); a path cut there is a cut-off
leaf, never a goal.

``p / c``: ``p`` is the product of the outcome probabilities along a path, ``c`` its refinement
cost estimate (:mod:`common.path_cost`: the sum, or the product, of its actions' generator
domain sizes). Each node keeps the **frontier** of its goal-ending paths: for every cost, the
most probable path of at most that cost (pairs that a cheaper, likelier path dominates are
dropped). A node's frontier is built from its successors' (extend every candidate by the
node's action), and its best ``p / c`` path is the frontier's best candidate: exact, because the
path maximising ``p / c`` is never dominated. Under the product the ratio factorises along the
path, so one candidate per node is kept; under the sum the frontier holds one candidate per
distinct cost at most, thinned to the :data:`MAX_FRONTIER` best ratios beyond that (an
approximation; ``bench/solve.py`` reports the largest frontier: 1 on the clear-delicate
problems, where every path below a node has the same length).
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from common.path_cost import SUM, CostModel
from coordinator.abstract_model import AbstractModel, Plan

MAX_FRONTIER = 64
"""Most candidates a node's frontier keeps (see the module docstring)."""

Candidate = tuple[float, float, int | None, int | None]
"""A goal-ending path below a node: ``(cost, probability, outcome, rest)``, where ``outcome`` is
the index of the named outcome it follows at the first step and ``rest`` the index of its
continuation in that successor's frontier (both ``None`` at a goal leaf)."""


@dataclass(frozen=True)
class Evaluation:
    """The unrolled plan below one (state, steps left, depth left).

    ``goal_probability``: probability of reaching a goal leaf; ``frontier``: the goal-ending
    paths below that no other path dominates (cheaper and at least as likely), cheapest first;
    ``best``: the index of the one with the largest ``p / c`` (``None`` at a leaf or when no path
    reaches the goal); ``paths``: RTL paths below (a leaf counts one); ``leaf``: the leaf kind
    when the node is one, else ``None``; ``action``: the plan's action at the node.
    """

    goal_probability: float
    frontier: tuple[Candidate, ...]
    best: int | None
    paths: int
    leaf: str | None
    action: int | None

    @property
    def best_ratio(self) -> float:
        """The largest ``p / c`` of a goal-ending path that starts with the node's action (0 when
        there is none)."""
        if self.best is None:
            return 0.0
        cost, probability, _, _ = self.frontier[self.best]
        return probability / cost


@dataclass(frozen=True)
class PathStepRef:
    """One step of an abstract RTL path: the action, the named outcome followed, and the abstract
    state and steps left after it."""

    action: int
    outcome: str
    probability: float
    successor: int
    steps_left: int | None


DEAD_END = Evaluation(0.0, (), None, 1, "dead_end", None)
CUTOFF = Evaluation(0.0, (), None, 1, "cutoff", None)


def best_candidate(frontier: tuple[Candidate, ...]) -> int | None:
    """The index of the candidate with the largest ``probability / cost`` (the first of equals)."""
    best, best_ratio = None, 0.0
    for i, (cost, probability, _, _) in enumerate(frontier):
        ratio = probability / cost
        if ratio > best_ratio:
            best, best_ratio = i, ratio
    return best


def prune(candidates: list[Candidate], model: CostModel) -> tuple[Candidate, ...]:
    """The frontier of ``candidates`` under ``model`` (see the module docstring)."""
    if not candidates:
        return ()
    if model.factorises:
        best = best_candidate(tuple(candidates))
        return () if best is None else (candidates[best],)
    candidates.sort(key=lambda c: (c[0], -c[1]))
    frontier: list[Candidate] = []
    for candidate in candidates:
        if not frontier or candidate[1] > frontier[-1][1]:
            frontier.append(candidate)
    if len(frontier) > MAX_FRONTIER:
        kept = sorted(frontier, key=lambda c: c[1] / c[0], reverse=True)[:MAX_FRONTIER]
        frontier = sorted(kept, key=lambda c: c[0])
    return tuple(frontier)


class PlanEvaluator:
    """Evaluations of one plan under one cost model, memoised (see the module docstring)."""

    def __init__(self, model: AbstractModel, plan: Plan, cost: CostModel = SUM) -> None:
        self.model = model
        self.plan = plan
        self.cost = cost
        self._goal = Evaluation(1.0, ((cost.empty, 1.0, None, None),), None, 1, "goal", None)
        self._memo: dict[tuple[int, int | None, int], Evaluation] = {}

    def leaf_kind(self, state: int, steps_left: int | None, depth_left: int) -> str | None:
        """The leaf kind of a node, or ``None`` when the plan acts there."""
        if self.model.task.is_goal(state):
            return "goal"
        if (steps_left is not None and steps_left <= 0) or depth_left <= 0:
            return "cutoff"
        if self.plan.action_for(state, steps_left) is None:
            return "dead_end"
        return None

    def evaluate(self, state: int, steps_left: int | None, depth_left: int) -> Evaluation:
        """The evaluation at one node (iterative, so deep plans do not hit the recursion limit)."""
        root = (state, steps_left, depth_left)
        if root in self._memo:
            return self._memo[root]
        stack = [root]
        while stack:
            key = stack[-1]
            if key in self._memo:
                stack.pop()
                continue
            s, left, depth = key
            kind = self.leaf_kind(s, left, depth)
            if kind is not None:
                self._memo[key] = {"goal": self._goal, "cutoff": CUTOFF,
                                   "dead_end": DEAD_END}[kind]
                stack.pop()
                continue
            action = self.plan.action_for(s, left)
            assert action is not None
            outcomes = self.model.outcomes(s, action)
            next_left = None if left is None else left - 1
            children = [(o.successor, next_left, depth - 1) for o in outcomes]
            missing = [c for c in children if c not in self._memo]
            if missing:
                stack.extend(missing)
                continue
            stack.pop()
            size, extend = float(self.model.domain_size(action)), self.cost.extend
            value, paths, candidates = 0.0, 0, []
            for i, (o, child) in enumerate(zip(outcomes, children)):
                ev = self._memo[child]
                value += o.probability * ev.goal_probability
                paths += ev.paths
                candidates.extend((extend(size, cost), o.probability * probability, i, j)
                                  for j, (cost, probability, _, _) in enumerate(ev.frontier))
            frontier = prune(candidates, self.cost)
            self._memo[key] = Evaluation(value, frontier, best_candidate(frontier), paths, None,
                                         action)
        return self._memo[root]

    def largest_frontier(self) -> int:
        """The most candidates any evaluated node keeps (the benchmark reports it)."""
        return max((len(ev.frontier) for ev in self._memo.values()), default=0)

    def best_path(self, state: int, steps_left: int | None, depth_left: int) -> list[PathStepRef]:
        """The goal-ending RTL path with the largest ``p / c`` from a node (empty when no path
        below reaches the goal)."""
        path: list[PathStepRef] = []
        ev = self.evaluate(state, steps_left, depth_left)
        index = ev.best
        while ev.leaf is None and index is not None:
            _, _, outcome, rest = ev.frontier[index]
            o = self.model.outcomes(state, ev.action)[outcome]
            next_left = None if steps_left is None else steps_left - 1
            path.append(PathStepRef(ev.action, o.name, o.probability, o.successor, next_left))
            state, steps_left, depth_left = o.successor, next_left, depth_left - 1
            ev, index = self.evaluate(state, steps_left, depth_left), rest
        return path if ev.leaf == "goal" else []

    def random_path(self, state: int, steps_left: int | None, depth_left: int,
                    rng: random.Random) -> list[PathStepRef]:
        """A goal-ending RTL path drawn at random (the paper's random-order baseline): at each
        step, a uniformly random outcome among those from which the goal is reachable."""
        path: list[PathStepRef] = []
        ev = self.evaluate(state, steps_left, depth_left)
        if ev.goal_probability <= 0.0:
            return path
        while ev.leaf is None:
            outcomes = self.model.outcomes(state, ev.action)
            next_left = None if steps_left is None else steps_left - 1
            evs = [self.evaluate(o.successor, next_left, depth_left - 1) for o in outcomes]
            live = [i for i, e in enumerate(evs) if e.goal_probability > 0.0]
            if not live:
                return []
            index = rng.choice(live)
            o = outcomes[index]
            path.append(PathStepRef(ev.action, o.name, o.probability, o.successor, next_left))
            state, steps_left, depth_left, ev = o.successor, next_left, depth_left - 1, evs[index]
        return path if ev.leaf == "goal" else []
