"""Concretize a sequence of abstract actions by backtracking over their refiners' candidates.

This is the "refine policy" step of the design (section 2): a refined RTL path prefix ends at a
concrete state; its unrefined suffix is a sequence of abstract actions, each with a *refiner*.
A refiner is any callable ``refiner(state, deadline)`` returning an iterable of candidates for
its action from concrete state ``state``, each either

- a :class:`Concretization`: sampled continuous values, a trajectory and the concrete successor
  state, or
- a :class:`Failure`: ground abstract facts saying why a candidate did not work (e.g.
  ``"(obstructs traj_red blue)"``), which "refine abstraction" adds to the abstract state.

A success only needs a ``state`` attribute (the successor the search continues from):
:class:`Concretization` is the simplest; ``workers.refiner.StepCandidate`` carries a whole
:class:`common.refinement.ActionConcretization` (the successor of every abstract outcome) and
continues from the outcome the RTL path follows. ``workers.refine_path`` binds a domain's
``workers.refiner.ActionRefiner`` into such a refiner.

Geometry enters only through refiners (grasp/pose generators, IK, motion planning), so the search
is tested with lambdas. ``deadline`` is a ``time.perf_counter()`` value: refiners are lazy
generators resumed later, so an absolute deadline is what they can honour.

Search (:func:`concretize`): depth-first; at each depth at most ``samples_per_action`` candidates
(successes and failures alike) are drawn from the refiner for the current prefix, then the search
backtracks to draw the next candidate one level up. The prefix is only ever extended, never edited:
a successful result is one concretization per action, in order.

When the search fails (no candidates left, or the deadline passed) it reports the *failure
depth*: the deepest action index at which a refiner ran out of candidates without one success,
together with the prefix of concretizations that led there (the first time that depth failed) and
the failure facts its refiner reported for that prefix. Everything above that depth could be
concretized, so this is the first action of the best partial refinement that could not be.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, Literal, Protocol, TypeVar

S = TypeVar("S")
S_co = TypeVar("S_co", covariant=True)


@dataclass(frozen=True)
class Concretization(Generic[S]):
    """One refined action: its name, sampled values, joint-space trajectory, successor state."""

    action: str
    values: tuple[tuple[str, object], ...]
    trajectory: tuple[tuple[float, ...], ...]
    state: S


@dataclass(frozen=True)
class Failure:
    """A failed candidate: ground abstract facts (PPDDL atoms as strings) and a human reason."""

    facts: tuple[str, ...]
    reason: str = ""


class Success(Protocol[S_co]):
    """What a successful candidate must offer the search: the state it continues from."""

    @property
    def state(self) -> S_co: ...


Candidate = Concretization | Failure
"""The simplest candidates; a refiner may yield any :class:`Success` instead of a
:class:`Concretization`."""
Refiner = Callable[[S, float], Iterable["Success[S] | Failure"]]


@dataclass(frozen=True)
class ConcretizationResult(Generic[S]):
    """Outcome of :func:`concretize`.

    - ``refined``: ``concretizations`` has one entry per action;
    - ``failed`` (every candidate tried) or ``timeout`` (the deadline passed first):
      ``concretizations`` is the prefix that led to ``failed_depth``, ``facts`` the failure facts
      reported there (first-seen order, no duplicates). ``failed_depth`` is ``None`` only for a
      timeout before any action ran out of candidates.

    ``samples`` counts the candidates drawn, over all depths; ``reasons`` are the human reasons
    of the failures at ``failed_depth`` (first-seen order, no duplicates). ``concretizations``
    holds whatever successes the refiners yielded (:class:`Concretization` or any
    :class:`Success`).
    """

    status: Literal["refined", "failed", "timeout"]
    concretizations: tuple[Any, ...]
    failed_depth: int | None = None
    facts: tuple[str, ...] = ()
    samples: int = 0
    samples_per_depth: tuple[int, ...] = field(default=())
    reasons: tuple[str, ...] = field(default=())

    @property
    def refined(self) -> bool:
        """Whether every action was concretized."""
        return self.status == "refined"


@dataclass
class _Level:
    """Search state of one depth: the candidate iterator and what it has produced so far."""

    candidates: Iterator[Any]
    drawn: int = 0
    successes: int = 0
    facts: list[str] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)


def concretize(
    state: S,
    refiners: Sequence[Refiner],
    *,
    max_time: float,
    samples_per_action: int = 10,
) -> ConcretizationResult[S]:
    """Concretize the actions whose refiners are ``refiners``, in order, from ``state``.

    ``max_time`` (seconds) bounds the whole search; ``samples_per_action`` bounds the candidates
    drawn from one refiner for one prefix. See the module docstring for the search and for what
    a failure reports.
    """
    if samples_per_action < 1:
        raise ValueError("samples_per_action must be at least 1")
    deadline = time.perf_counter() + max_time
    n = len(refiners)
    if n == 0:
        return ConcretizationResult("refined", ())
    prefix: list[Any] = []
    levels: list[_Level] = [_Level(iter(refiners[0](state, deadline)))]
    counts = [0] * n
    deepest_failure: tuple[int, tuple[Any, ...], tuple[str, ...], tuple[str, ...]] | None = None

    def fail(status) -> ConcretizationResult[S]:
        if deepest_failure is None:
            return ConcretizationResult(status, (), None, (), sum(counts), tuple(counts))
        depth, failed_prefix, facts, reasons = deepest_failure
        return ConcretizationResult(
            status, failed_prefix, depth, facts, sum(counts), tuple(counts), reasons
        )

    while levels:
        depth = len(levels) - 1
        level = levels[-1]
        if time.perf_counter() >= deadline:
            return fail("timeout")
        candidate = None
        if level.drawn < samples_per_action:
            candidate = next(level.candidates, None)
        if candidate is None:
            if level.drawn < samples_per_action and time.perf_counter() >= deadline:
                # The refiner stopped because the deadline passed, not for want of candidates.
                return fail("timeout")
            # This level is exhausted for the current prefix: record it, then backtrack.
            if level.successes == 0 and (deepest_failure is None or depth > deepest_failure[0]):
                deepest_failure = (
                    depth,
                    tuple(prefix),
                    tuple(dict.fromkeys(level.facts)),
                    tuple(dict.fromkeys(r for r in level.reasons if r)),
                )
            levels.pop()
            if prefix:
                prefix.pop()
            continue
        level.drawn += 1
        counts[depth] += 1
        if isinstance(candidate, Failure):
            level.facts.extend(candidate.facts)
            level.reasons.append(candidate.reason)
            continue
        level.successes += 1
        prefix.append(candidate)
        if depth + 1 == n:
            return ConcretizationResult(
                "refined", tuple(prefix), None, (), sum(counts), tuple(counts)
            )
        levels.append(_Level(iter(refiners[depth + 1](candidate.state, deadline))))
    return fail("failed")


def from_candidates(candidates: Callable[[S], Iterable[Candidate]]) -> Refiner:
    """A refiner from a deadline-free candidate function (e.g. a finite list of samples)."""

    def refiner(state: S, deadline: float) -> Iterator[Candidate]:
        for candidate in candidates(state):
            if time.perf_counter() >= deadline:
                return
            yield candidate

    return refiner


__all__ = [
    "Candidate",
    "Concretization",
    "ConcretizationResult",
    "Failure",
    "Refiner",
    "Success",
    "concretize",
    "from_candidates",
]
