"""A problem's abstract level as the coordinator uses it: the ground task, abstract plans, and the
refiners' named outcomes of every ground action.

One :class:`AbstractModel` per problem. It grounds the domain's PPDDL once, with the domain's
open predicates kept as fluents, so every model of the plan refinement graph (the initial abstract
state plus learned failure facts) is a state of the same task, and one solver per horizon serves
every replan (``LAOStar`` keeps its tables across calls: a replan from a state with one more
``obstructs`` fact reuses what earlier solves learned about the rest of the space).

A :class:`Plan` is what a solve (or an exploration step) gives: an abstract policy, state (and
steps left, under a finite horizon) -> ground action, closed under the outcomes of its actions.
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable, Mapping
from dataclasses import dataclass, field

from common.grounding import GroundTask, ground
from common.outcome_match import MatchedOutcome, match_outcomes
from common.ppddl import load_texts
from common.problem import ProblemInstance
from common.refinement import ActionRef, GroundOutcome
from coordinator.ssp import LAOStar

HORIZON_GROWTH = 4
"""Times a finite horizon is doubled when the goal is unreachable within it, before the
horizon is dropped (unbounded)."""


@dataclass(frozen=True)
class Plan:
    """An abstract policy from one state.

    ``policy`` maps a state (``horizon is None``) or a ``(state, steps_left)`` pair to an action
    index; ``goal_probability`` is the solver's value at the root.
    """

    root: int
    steps_left: int | None
    policy: Mapping[Hashable, int]
    goal_probability: float
    horizon: int | None
    forced: tuple[Hashable, int] | None = None

    def action_for(self, state: int, steps_left: int | None) -> int | None:
        """The action at ``state`` (with ``steps_left`` under a finite horizon), or ``None`` where
        the policy stops (goal, dead end, horizon used up)."""
        key: Hashable = state if self.horizon is None else (state, steps_left)
        if self.forced is not None and self.forced[0] == key:
            return self.forced[1]
        return self.policy.get(key)


@dataclass
class AbstractModel:
    """The ground task of a problem and its solvers (see the module docstring)."""

    instance: ProblemInstance
    task: GroundTask = field(init=False)
    horizon: int | None = field(init=False)

    def __post_init__(self) -> None:
        name = f"<{self.instance.domain}/{self.instance.name}>"
        parsed = load_texts([
            (self.instance.domain_pddl, f"{name}/domain.pddl"),
            (self.instance.problem_pddl, f"{name}/problem.pddl"),
        ])
        self.task = ground(parsed, open_predicates=self.instance.open_predicates)
        self.horizon = self.instance.horizon
        self._solvers: dict[int | None, LAOStar] = {}
        self._named: dict[tuple[int, int], tuple[MatchedOutcome, ...]] = {}
        self._refs: dict[int, ActionRef] = {}
        self._ground: dict[int, tuple[GroundOutcome, ...]] = {}

    # -- the abstract level ---------------------------------------------------------------------

    @property
    def init(self) -> int:
        return self.task.init

    def action_ref(self, action: int) -> ActionRef:
        """The ground action as the refiners name it."""
        ref = self._refs.get(action)
        if ref is None:
            a = self.task.actions[action]
            ref = self._refs[action] = ActionRef(a.schema, a.args)
        return ref

    def domain_size(self, action: int) -> int:
        """The generator domain size of an action's schema (its refinement cost estimate)."""
        return int(self.instance.domain_sizes.get(self.task.actions[action].schema, 1))

    def outcomes(self, state: int, action: int) -> tuple[MatchedOutcome, ...]:
        """The refiners' named outcomes of ``action`` in ``state``, with abstract successors
        (checked against the PPDDL; :class:`~common.outcome_match.OutcomeMismatch` if they
        disagree)."""
        key = (state, action)
        found = self._named.get(key)
        if found is None:
            named = self.named_outcomes(action)
            found = self._named[key] = match_outcomes(self.task, state, action, named)
        return found

    def named_outcomes(self, action: int) -> tuple[GroundOutcome, ...]:
        """The refiners' named outcomes of a ground action (name, probability, effect), as the
        instance gives them: they depend on the action alone, so they are asked for once."""
        found = self._ground.get(action)
        if found is None:
            found = self._ground[action] = tuple(self.instance.outcomes(self.action_ref(action)))
        return found

    def with_facts(self, state: int, facts: tuple[str, ...]) -> int:
        """``state`` with failure facts added."""
        return self.task.with_facts(state, facts)

    # -- solving --------------------------------------------------------------------------------

    def solve(self, state: int, steps_left: int | None, max_time: float = math.inf) -> Plan:
        """The solver's policy from ``state`` with ``steps_left`` actions left (``None``:
        unbounded), within ``max_time`` seconds (``SolverTimeout`` otherwise). Runs in one
        thread at a time (solvers are not thread-safe): the planner's, once the loop runs."""
        solver = self._solvers.get(steps_left)
        if solver is None:
            solver = self._solvers[steps_left] = LAOStar(self.task, horizon=steps_left)
        result = solver.solve(state, max_time=max_time)
        return Plan(state, steps_left, result.policy, result.goal_probability, steps_left)

    def solve_growing(self, state: int, max_time: float = math.inf) -> Plan:
        """:meth:`solve` from the initial horizon, doubling it while the goal is unreachable
        (at most :data:`HORIZON_GROWTH` times), then unbounded; all within ``max_time``
        seconds."""
        started = time.perf_counter()

        def left() -> float:
            return max(max_time - (time.perf_counter() - started), 1e-3)

        horizon = self.horizon
        plan = self.solve(state, horizon, left())
        grown = 0
        while plan.goal_probability <= 0.0 and horizon is not None:
            grown += 1
            horizon = None if grown > HORIZON_GROWTH else horizon * 2
            plan = self.solve(state, horizon, left())
        self.horizon = horizon
        return plan

    def explore_plan(self, state: int, steps_left: int | None, action: int,
                     max_time: float = math.inf) -> Plan:
        """A plan that takes ``action`` at ``state`` and then follows the solver's policy from
        each successor (the exploration step that keeps the search probabilistically complete)."""
        policy: dict[Hashable, int] = {}
        value = 0.0
        started = time.perf_counter()
        next_left = None if steps_left is None else steps_left - 1
        for outcome in self.outcomes(state, action):
            if next_left is not None and next_left < 0:
                continue
            left = max_time - (time.perf_counter() - started)
            sub = self.solve(outcome.successor, next_left, max_time=max(left, 1e-3))
            for key, a in sub.policy.items():
                policy.setdefault(key, a)
            value += outcome.probability * sub.goal_probability
        root_key: Hashable = state if steps_left is None else (state, steps_left)
        return Plan(state, steps_left, policy, value, steps_left, forced=(root_key, action))
