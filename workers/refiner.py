"""The refiner interface: what a domain implements for each abstract action schema.

An :class:`ActionRefiner` has, for one schema (``pick``, ``place``...), a generator
``generate(state, action, outcomes, context)``: candidate concretizations of the ground action
from the concrete state ``state``, lazily, each either an
:class:`~common.refinement.ActionConcretization` (values, trajectory, and the concrete successor
of **every** outcome in ``outcomes``, with the same names, probabilities and effects: build it
with :func:`concretization`) or a :class:`~workers.concretize.Failure` (ground abstract facts
saying why this candidate did not work, e.g. ``(obstructs traj_t1 can7)``: the bodies hit by the
best attempted motion). ``outcomes`` are the job step's (:class:`~common.refinement.PathStep`):
the coordinator's abstract model is the one source of truth for what an action's outcomes are,
and a refiner only knows what each outcome's name means concretely. The generator may be
infinite; the search draws at most the budget's samples per action from it, and it must stop
once ``context.deadline`` has passed.

A generator is resumed after other refiners have used the world (backtracking), so it must put
the world in the state it needs before every piece of work (``workers.world.set_state``), never
rely on what it left there before a ``yield``.

A domain provides a :data:`RefinerFactory`: ``factory(world, params) -> {schema: ActionRefiner}``,
called once per problem by ``workers.world_cache`` with the problem's world and its plain-data
parameters. :func:`bind_step` turns one step of an RTL path (a ground action, its outcomes and
the outcome the path follows) into a refiner for :func:`workers.concretize.concretize`.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from common.concrete_state import ConcreteState
from common.refinement import (
    ActionConcretization,
    ActionRef,
    GroundOutcome,
    OutcomeState,
    PathStep,
    Segment,
)
from workers.concretize import Failure, Refiner

CONFIG_TOL = 1e-6
"""How far (max-norm) a trajectory's first waypoint may be from the state's configuration."""


@dataclass(frozen=True)
class RefineContext:
    """What one call of a generator may spend: an absolute ``deadline`` (``time.perf_counter()``
    value), a ``seed`` for its random choices, and a cap ``motion_time`` per motion plan."""

    deadline: float
    seed: int
    motion_time: float

    def remaining(self) -> float:
        """Seconds left before the deadline (0 when it has passed)."""
        return max(0.0, self.deadline - time.perf_counter())

    def expired(self) -> bool:
        """Whether the deadline has passed."""
        return time.perf_counter() >= self.deadline

    def motion_budget(self) -> float:
        """Seconds for the next motion-planning call: ``motion_time``, capped by what is left."""
        return min(self.motion_time, self.remaining())


Candidate = ActionConcretization | Failure
Outcomes = tuple[GroundOutcome, ...]
GenerateFn = Callable[[ConcreteState, ActionRef, Outcomes, RefineContext], Iterable[Candidate]]


@dataclass(frozen=True)
class ActionRefiner:
    """A domain's refiner for one abstract action schema (see the module docstring)."""

    schema: str
    generate: GenerateFn


class RefinerContractError(RuntimeError):
    """A refiner yielded a concretization that breaks the interface (a programming error)."""


def concretization(action: ActionRef, values: Sequence[tuple[str, Any]],
                   segments: Sequence[Segment], successors: Mapping[str, ConcreteState],
                   outcomes: Outcomes,
                   outcome_segments: Mapping[str, Sequence[Segment]] | None = None,
                   ) -> ActionConcretization:
    """The concretization of ``action`` with ``values`` and ``segments`` whose outcomes are
    ``outcomes`` (names, probabilities and effects as given), each with its concrete successor
    from ``successors`` (by name) and the motion only it makes (``outcome_segments``, by name;
    none by default); :class:`RefinerContractError` naming an outcome the refiner has no
    successor for (the job's action has an outcome this refiner does not know)."""
    missing = [o.name for o in outcomes if o.name not in successors]
    if missing:
        raise RefinerContractError(
            f"{action.name}: no concrete successor for outcome(s) {missing} (this refiner knows "
            f"{sorted(successors)})")
    return ActionConcretization(
        action, tuple(values), tuple(segments),
        tuple(OutcomeState(o.name, o.probability, o.effect, successors[o.name],
                           tuple((outcome_segments or {}).get(o.name, ())))
              for o in outcomes))


RefinerLibrary = Mapping[str, ActionRefiner]
"""A domain's refiners by schema name."""
RefinerFactory = Callable[[Any, Mapping[str, Any]], RefinerLibrary]
"""``factory(world, params)``: a domain's refiners for one problem's world."""


@dataclass(frozen=True)
class StepCandidate:
    """A success for :func:`workers.concretize.concretize`: the action's concretization and the
    successor state of the outcome the RTL path follows (where the search continues)."""

    concretization: ActionConcretization
    state: ConcreteState


def step_seed(seed: int, depth: int, call: int) -> int:
    """The seed of the ``call``-th generator started at ``depth`` of a job with ``seed``:
    reproducible across processes, different for every (depth, call)."""
    return random.Random(f"stamp/{seed}/{depth}/{call}").randrange(2**31)


def _check(
    candidate: ActionConcretization, action: ActionRef, expected: Outcomes,
    start: tuple[float, ...] | None,
) -> None:
    """Raise :class:`RefinerContractError` unless ``candidate`` honours the interface."""
    if candidate.action != action:
        raise RefinerContractError(f"asked for {action.name}, got {candidate.action.name}")
    got = [(o.name, o.probability, o.effect) for o in candidate.outcomes]
    want = [(o.name, o.probability, o.effect) for o in expected]
    if sorted(got) != sorted(want):
        raise RefinerContractError(
            f"{action.name}: successors for outcomes {got}, the action has {want}"
        )
    if not candidate.segments or not candidate.segments[0].path:
        raise RefinerContractError(f"{action.name}: a concretization needs a trajectory")
    if start is not None:
        first = candidate.segments[0].path[0]
        if len(first) != len(start) or max(
            (abs(a - b) for a, b in zip(first, start)), default=0.0
        ) > CONFIG_TOL:
            raise RefinerContractError(
                f"{action.name}: the trajectory does not start at the state's configuration"
            )


def bind_step(
    refiner: ActionRefiner,
    step: PathStep,
    *,
    seed: int,
    depth: int,
    motion_time: float,
    config_of: Callable[[ConcreteState], tuple[float, ...]] | None = None,
) -> Refiner:
    """A :func:`~workers.concretize.concretize` refiner for one RTL-path step.

    Every concretization the domain's refiner yields is checked against the interface (the
    step's outcome names, probabilities and effects, a trajectory starting at
    ``config_of(state)`` when given) and wrapped in a :class:`StepCandidate` that continues from
    the successor of the outcome the step follows. Each call (one per prefix the search tries)
    gets its own seed, :func:`step_seed`.
    """
    action, expected = step.action, step.outcomes
    calls = [0]

    def run(state: ConcreteState, deadline: float) -> Iterator[StepCandidate | Failure]:
        context = RefineContext(deadline, step_seed(seed, depth, calls[0]), motion_time)
        calls[0] += 1
        start = None if config_of is None else tuple(config_of(state))
        for candidate in refiner.generate(state, action, expected, context):
            if isinstance(candidate, Failure):
                yield candidate
            else:
                _check(candidate, action, expected, start)
                yield StepCandidate(candidate, candidate.outcome(step.outcome).state)
            if context.expired():
                return

    return run


__all__ = [
    "ActionRefiner",
    "Candidate",
    "Failure",
    "GenerateFn",
    "Outcomes",
    "RefineContext",
    "RefinerContractError",
    "RefinerFactory",
    "RefinerLibrary",
    "StepCandidate",
    "bind_step",
    "concretization",
    "step_seed",
]
