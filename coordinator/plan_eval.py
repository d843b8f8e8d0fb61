"""What an abstract plan promises below a node that is not refined yet: goal probability, RTL path
count, and the RTL path with the largest ``p / c``.

The unrefined part of the policy tree is never stored: below a frontier node it is the plan
unrolled, which :class:`PlanEvaluator` evaluates by dynamic programming over (abstract state,
steps left, depth left), memoised per plan, so the coordinator's state stays linear in what was
refined (the design's section 2), not in the number of RTL paths. The depth bound cuts the
unrolling of plans that may loop (an unbounded-horizon retry); a path cut there is a cut-off
leaf, never a goal.

``p / c``: ``p`` is the product of the outcome probabilities along a path, ``c`` the product of the
generator domain sizes of its actions (the paper's refinement-cost estimate), so the best ratio
factorises along the path and the maximising path is found by the same recursion.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from coordinator.abstract_model import AbstractModel, Plan


@dataclass(frozen=True)
class Evaluation:
    """The unrolled plan below one (state, steps left, depth left).

    ``goal_probability``: probability of reaching a goal leaf; ``best_ratio``: the largest
    ``p / c`` of a path ending at a goal leaf (0 if none); ``best_outcome``: the index of the named
    outcome that path follows at the first step (``None`` at a leaf); ``paths``: RTL paths below
    (a leaf counts one); ``leaf``: the leaf kind when the node is one, else ``None``.
    """

    goal_probability: float
    best_ratio: float
    best_outcome: int | None
    paths: int
    leaf: str | None
    action: int | None


@dataclass(frozen=True)
class PathStepRef:
    """One step of an abstract RTL path: the action, the named outcome followed, and the abstract
    state and steps left after it."""

    action: int
    outcome: str
    probability: float
    successor: int
    steps_left: int | None


GOAL = Evaluation(1.0, 1.0, None, 1, "goal", None)
DEAD_END = Evaluation(0.0, 0.0, None, 1, "dead_end", None)
CUTOFF = Evaluation(0.0, 0.0, None, 1, "cutoff", None)


class PlanEvaluator:
    """Evaluations of one plan, memoised (see the module docstring)."""

    def __init__(self, model: AbstractModel, plan: Plan) -> None:
        self.model = model
        self.plan = plan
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
                self._memo[key] = {"goal": GOAL, "cutoff": CUTOFF, "dead_end": DEAD_END}[kind]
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
            cost = self.model.domain_size(action)
            value, best, best_index, paths = 0.0, 0.0, None, 0
            for i, (o, child) in enumerate(zip(outcomes, children)):
                ev = self._memo[child]
                value += o.probability * ev.goal_probability
                ratio = o.probability * ev.best_ratio / cost
                if ratio > best:
                    best, best_index = ratio, i
                paths += ev.paths
            self._memo[key] = Evaluation(value, best, best_index, paths, None, action)
        return self._memo[root]

    def best_path(self, state: int, steps_left: int | None, depth_left: int) -> list[PathStepRef]:
        """The goal-ending RTL path with the largest ``p / c`` from a node (empty when no path
        below reaches the goal)."""
        return self._follow(state, steps_left, depth_left, lambda ev, outcomes, evs: ev.best_outcome)

    def random_path(self, state: int, steps_left: int | None, depth_left: int,
                    rng: random.Random) -> list[PathStepRef]:
        """A goal-ending RTL path drawn at random (the paper's random-order baseline): at each
        step, a uniformly random outcome among those from which the goal is reachable."""

        def pick(ev: Evaluation, outcomes, evs) -> int | None:
            live = [i for i, e in enumerate(evs) if e.goal_probability > 0.0]
            return rng.choice(live) if live else None

        return self._follow(state, steps_left, depth_left, pick)

    def _follow(self, state, steps_left, depth_left, choose) -> list[PathStepRef]:
        path: list[PathStepRef] = []
        ev = self.evaluate(state, steps_left, depth_left)
        if ev.goal_probability <= 0.0:
            return path
        while ev.leaf is None:
            outcomes = self.model.outcomes(state, ev.action)
            next_left = None if steps_left is None else steps_left - 1
            evs = [self.evaluate(o.successor, next_left, depth_left - 1) for o in outcomes]
            index = choose(ev, outcomes, evs)
            if index is None:
                return []
            o = outcomes[index]
            path.append(PathStepRef(ev.action, o.name, o.probability, o.successor, next_left))
            state, steps_left, depth_left, ev = o.successor, next_left, depth_left - 1, evs[index]
        return path if ev.leaf == "goal" else []
