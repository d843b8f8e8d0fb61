"""The refiner interface: what a domain implements for each abstract action schema.

An :class:`ActionRefiner` says, for one schema (``pick``, ``place``...):

- ``domain_size``: how many candidates its generator is counted as having (grasps times
  trajectories per grasp...), the refinement cost estimate ``c`` of the p/c priority;
- ``outcomes(action)``: the abstract outcomes of a ground action, with probabilities and effects;
- ``generate(state, action, context)``: candidate concretizations of the ground action from the
  concrete state ``state``, lazily, each either an
  :class:`~common.refinement.ActionConcretization` (values, trajectory, and the concrete
  successor of **every** outcome ``outcomes(action)`` lists, with the same names and
  probabilities) or a :class:`~workers.concretize.Failure` (ground abstract facts saying why this
  candidate did not work, e.g. ``(obstructs traj_t1 can7)``: the bodies hit by the best attempted
  motion). The generator may be infinite; the search draws at most the budget's samples per
  action from it, and it must stop once ``context.deadline`` has passed.

A generator is resumed after other refiners have used the world (backtracking), so it must put
the world in the state it needs before every piece of work (``workers.world.set_state``), never
rely on what it left there before a ``yield``.

A domain provides a :data:`RefinerFactory`: ``factory(world, params) -> {schema: ActionRefiner}``,
called once per problem by ``workers.world_cache`` with the problem's world and its plain-data
parameters. :func:`bind_step` turns one step of an RTL path (a ground action and the outcome the
path follows) into a refiner for :func:`workers.concretize.concretize`.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from common.concrete_state import ConcreteState
from common.refinement import ActionConcretization, ActionRef, GroundOutcome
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
GenerateFn = Callable[[ConcreteState, ActionRef, RefineContext], Iterable[Candidate]]
OutcomesFn = Callable[[ActionRef], tuple[GroundOutcome, ...]]


@dataclass(frozen=True)
class ActionRefiner:
    """A domain's refiner for one abstract action schema (see the module docstring)."""

    schema: str
    domain_size: int
    outcomes: OutcomesFn
    generate: GenerateFn

    def __post_init__(self) -> None:
        if self.domain_size < 1:
            raise ValueError("a generator domain has at least one element")


RefinerLibrary = Mapping[str, ActionRefiner]
"""A domain's refiners by schema name."""
RefinerFactory = Callable[[Any, Mapping[str, Any]], RefinerLibrary]
"""``factory(world, params)``: a domain's refiners for one problem's world."""


class RefinerContractError(RuntimeError):
    """A refiner yielded a concretization that breaks the interface (a programming error)."""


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
    candidate: ActionConcretization, action: ActionRef, expected: tuple[GroundOutcome, ...],
    start: tuple[float, ...] | None,
) -> None:
    """Raise :class:`RefinerContractError` unless ``candidate`` honours the interface."""
    if candidate.action != action:
        raise RefinerContractError(f"asked for {action.name}, got {candidate.action.name}")
    got = [(o.name, o.probability) for o in candidate.outcomes]
    want = [(o.name, o.probability) for o in expected]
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
    action: ActionRef,
    outcome: str,
    *,
    seed: int,
    depth: int,
    motion_time: float,
    config_of: Callable[[ConcreteState], tuple[float, ...]] | None = None,
) -> Refiner:
    """A :func:`~workers.concretize.concretize` refiner for one RTL-path step.

    Every concretization the domain's refiner yields is checked against the interface (outcome
    names and probabilities, a trajectory starting at ``config_of(state)`` when given) and
    wrapped in a :class:`StepCandidate` that continues from outcome ``outcome``'s successor.
    Each call (one per prefix the search tries) gets its own seed, :func:`step_seed`.
    """
    expected = refiner.outcomes(action)
    if outcome not in [o.name for o in expected]:
        raise ValueError(
            f"{action.name} has outcomes {[o.name for o in expected]}, not {outcome!r}"
        )
    calls = [0]

    def step(state: ConcreteState, deadline: float) -> Iterator[StepCandidate | Failure]:
        context = RefineContext(deadline, step_seed(seed, depth, calls[0]), motion_time)
        calls[0] += 1
        start = None if config_of is None else tuple(config_of(state))
        for candidate in refiner.generate(state, action, context):
            if isinstance(candidate, Failure):
                yield candidate
            else:
                _check(candidate, action, expected, start)
                yield StepCandidate(candidate, candidate.outcome(outcome).state)
            if context.expired():
                return

    return step


__all__ = [
    "ActionRefiner",
    "Candidate",
    "Failure",
    "GenerateFn",
    "OutcomesFn",
    "RefineContext",
    "RefinerContractError",
    "RefinerFactory",
    "RefinerLibrary",
    "StepCandidate",
    "bind_step",
    "step_seed",
]
