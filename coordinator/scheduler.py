"""The scheduler: one worker pool shared by every problem being solved.

A :class:`Scheduler` owns the dispatcher (``coordinator.worker_pool.WorkerPool`` over zenoh, or
any object with the same methods) and drives each problem's :class:`~coordinator.solve_state.
SolveState`. One turn (:meth:`Scheduler.advance`, then :meth:`Scheduler.wait`):

1. run the commands other threads queued (:meth:`call_soon`: submit, cancel, read a policy);
2. start queued problems, highest ``priority`` first, up to ``max_active`` at once;
3. hand the idle workers out by a **fair share** weighted by ``priority``: one at a time, to the
   problem with the fewest jobs in flight per unit of priority among those that can use one
   more (its demand: unleased frontier nodes), so a problem in its serial first-path phase
   leaves the other workers to the others. The workers whose answers just came get their next
   jobs here, from the frontier as it stands, without waiting for those answers to be merged
   (their jobs still count as in flight until then);
4. step every active problem with the answers of its jobs (routed by job id), its planner's
   plans and its time limit and target coverage; then hand out again whatever workers are
   still idle, from what the merges added;
5. warm up the workers still idle: a job of no steps that builds a running problem's world
   (its root solve may still be under way), for each (worker, scene) not seen yet;
6. publish a snapshot of every problem that changed (``listener`` and :meth:`advance`'s
   return), finished problems included;

then wait for the pool's next event (or a wake-up: a command, a plan ready). Answers for a
problem that was cancelled or has finished are dropped (:attr:`Scheduler.dropped`). An error
inside one problem's solve (a domain bug, a solver error) fails that problem only.

Threading: every method but :meth:`call_soon` runs in the scheduler's thread (the thread of
:meth:`serve`, or the caller of :meth:`follow`). Nothing here imports PyBullet or OMPL.
"""

from __future__ import annotations

import itertools
import logging
import queue
import secrets
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, Protocol

from common.problem import ProblemInstance
from common.refinement import RefinementJob
from coordinator.abstract_model import AbstractModel
from coordinator.events import JobDone, JobLost
from coordinator.solve_state import SolveState
from coordinator.solve_types import CoverageSnapshot, SolveOptions

log = logging.getLogger(__name__)

POLL_S = 0.05
"""Seconds a turn waits for worker events when nothing wakes it."""


class Dispatcher(Protocol):
    """What the scheduler needs from the worker side (``coordinator.worker_pool.WorkerPool``);
    ``wake()``, when the dispatcher has it, makes a waiting ``events`` return at once."""

    def submit(self, job: RefinementJob, *, worker_id: str | None = None,
               avoid: Sequence[str] = ()) -> str | None: ...

    def events(self, timeout: float) -> list[Any]: ...

    def idle_workers(self) -> list[str]: ...

    def workers(self) -> list[Any]: ...

    def worker_count(self) -> int: ...


@dataclass(eq=False)
class Problem:
    """A problem the scheduler knows: its id, its solve, its place in line."""

    id: str
    state: SolveState
    seq: int
    submitted_at: float = field(default_factory=time.time)
    started_at: float | None = None
    last: CoverageSnapshot | None = None
    """The last snapshot published."""

    @property
    def priority(self) -> float:
        return self.state.options.priority


class Listener(Protocol):
    """Who hears about problems (the HTTP service's hub); called in the scheduler's thread:
    every snapshot published, every problem's end, and ``tick()`` once a turn."""

    def snapshot(self, problem: Problem, snap: CoverageSnapshot) -> None: ...

    def finished(self, problem: Problem) -> None: ...

    def tick(self) -> None: ...


class Scheduler:
    """Every problem on one pool (see the module docstring)."""

    def __init__(self, dispatcher: Dispatcher, *, max_active: int | None = None,
                 listener: Listener | None = None, poll_interval: float = POLL_S) -> None:
        if max_active is not None and max_active < 1:
            raise ValueError("max_active must be at least 1")
        self.dispatcher = dispatcher
        self.max_active = max_active
        self.listener = listener
        self.poll_interval = poll_interval
        self.token = secrets.token_hex(3)
        """Starts every job id, so jobs of schedulers sharing workers never collide."""
        self.dropped = 0
        """Answers and losses of jobs whose problem had ended (or warm-ups) that were dropped."""
        self.foreign = 0
        """Of those, answers to jobs this scheduler never sent (another coordinator's)."""
        self._problems: dict[str, Problem] = {}
        self._queued: list[Problem] = []
        self._active: list[Problem] = []
        self._owner: dict[str, Problem] = {}
        self._routed: dict[str, list[JobDone | JobLost]] = {}
        self._warm_ups: set[str] = set()
        self._warmed: set[tuple[str, str]] = set()
        self._commands: queue.SimpleQueue[tuple[Callable[[], Any], Future]] = queue.SimpleQueue()
        self._seq = itertools.count()

    # -- problems -------------------------------------------------------------------------------

    def submit(self, instance: ProblemInstance, options: SolveOptions = SolveOptions(), *,
               problem_id: str | None = None, model: AbstractModel | None = None) -> Problem:
        """Queue a problem (it starts at the next turn with room for it); ``model`` skips
        grounding (tests)."""
        problem_id = problem_id or f"p{len(self._problems) + 1}"
        if problem_id in self._problems:
            raise ValueError(f"problem {problem_id!r} exists already")
        wake = getattr(self.dispatcher, "wake", None)
        state = SolveState(instance, options, job_prefix=f"{self.token}/{problem_id}",
                           model=model, notify=wake)
        problem = Problem(problem_id, state, next(self._seq))
        self._problems[problem_id] = problem
        self._queued.append(problem)
        return problem

    def problem(self, problem_id: str) -> Problem:
        """The problem ``problem_id``; ``KeyError`` if the scheduler does not know it."""
        return self._problems[problem_id]

    def problems(self) -> list[Problem]:
        return list(self._problems.values())

    def cancel(self, problem_id: str) -> bool:
        """Cancel a problem that has not ended; ``False`` if it has (``KeyError`` if unknown)."""
        problem = self._problems[problem_id]
        if problem.state.finished:
            return False
        problem.state.cancel()
        if problem in self._queued:  # never started: its end is published with the others
            self._queued.remove(problem)
            self._active.append(problem)
        return True

    def forget(self, problem_id: str) -> None:
        """Drop a finished problem (its solve, its DAG) from memory."""
        problem = self._problems[problem_id]
        if not problem.state.finished:
            raise ValueError(f"problem {problem_id!r} has not ended")
        del self._problems[problem_id]
        for job_id in [j for j, p in self._owner.items() if p is problem]:
            del self._owner[job_id]

    def worker_rows(self) -> list[dict[str, Any]]:
        """Every worker as plain data (``WorkerInfo.to_plain()``), with ``problem``: the id of
        the problem whose job it holds."""
        rows = []
        for info in self.dispatcher.workers():
            row = info.to_plain() if hasattr(info, "to_plain") else {"worker_id": str(info)}
            owner = self._owner.get(row.get("job_id") or "")
            row["problem"] = None if owner is None else owner.id
            rows.append(row)
        return rows

    def call_soon(self, fn: Callable[[], Any]) -> Future:
        """Run ``fn()`` in the scheduler's thread at the start of the next turn (callable from
        any thread); the future has its result or its exception."""
        future: Future = Future()
        self._commands.put((fn, future))
        wake = getattr(self.dispatcher, "wake", None)
        if wake is not None:
            wake()
        return future

    # -- the loops ------------------------------------------------------------------------------

    def follow(self, problem_id: str) -> Iterator[CoverageSnapshot]:
        """Run turns until ``problem_id`` ends, yielding its snapshots (the CLI's loop)."""
        problem = self._problems[problem_id]
        while True:
            for p, snap in self.advance():
                if p is problem:
                    yield snap
            if problem.state.finished and problem.last is not None and (
                    problem.last.status == problem.state.status):
                return
            self.wait()

    def serve(self, stop: threading.Event) -> None:
        """Run turns until ``stop`` is set (the service's loop)."""
        while not stop.is_set():
            self.advance()
            self.wait()

    def wait(self, timeout: float | None = None) -> None:
        """Wait for the pool's next events (up to ``timeout``, default the poll interval) and
        route them to their problems for the next turn."""
        for event in self.dispatcher.events(self.poll_interval if timeout is None else timeout):
            self._route(event)

    def advance(self) -> list[tuple[Problem, CoverageSnapshot]]:
        """One turn without the wait (see the module docstring); the snapshots published."""
        self._run_commands()
        self._start_queued()
        # Workers whose answers just came are idle now: they get jobs from the frontier as it
        # stands before those answers are merged (they wait no merge), then whoever is still
        # idle gets jobs from what the merges added.
        self._dispatch()
        for problem in self._active:
            self._guarded(problem, lambda p=problem: p.state.step(self._routed.pop(p.id, ())))
        self._dispatch()
        self._warm_up()
        return self._publish()

    # -- one turn -------------------------------------------------------------------------------

    def _run_commands(self) -> None:
        while True:
            try:
                fn, future = self._commands.get_nowait()
            except queue.Empty:
                return
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(fn())
            except Exception as exc:  # noqa: BLE001 - the caller gets it through the future
                future.set_exception(exc)

    def _start_queued(self) -> None:
        self._queued.sort(key=lambda p: (-p.priority, p.seq))
        while self._queued and (self.max_active is None or len(self._active) < self.max_active):
            problem = self._queued.pop(0)
            problem.started_at = time.time()
            self._active.append(problem)
            self._guarded(problem, problem.state.start)

    def _guarded(self, problem: Problem, run: Callable[[], Any]) -> Any:
        """``run()``, failing ``problem`` alone if it raises."""
        try:
            return run()
        except Exception as exc:  # noqa: BLE001 - one problem's error must not stop the others
            log.exception("problem %s failed", problem.id)
            problem.state.fail(f"{type(exc).__name__}: {exc}")
            return None

    def _route(self, event: Any) -> None:
        if not isinstance(event, JobDone | JobLost):
            return  # a worker came or went: every snapshot shows the count
        job_id = event.result.job_id if isinstance(event, JobDone) else event.job.job_id
        if job_id in self._warm_ups:
            self._warm_ups.discard(job_id)
            self.dropped += 1
            return
        problem = self._owner.get(job_id)
        if problem is None or problem.state.finished:
            self.dropped += 1
            if not job_id.startswith(f"{self.token}/"):
                self.foreign += 1
            return
        self._routed.setdefault(problem.id, []).append(event)

    def _dispatch(self) -> None:
        idle = len(self.dispatcher.idle_workers())
        if not idle:
            return
        refining = [p for p in self._active if p.state.refining]
        demand = {p.id: self._guarded(p, lambda p=p: p.state.demand(idle)) or 0
                  for p in refining}
        share = fair_share(refining, demand, idle)
        for problem in refining:
            if share.get(problem.id):
                jobs = self._guarded(problem, lambda p=problem: p.state.jobs(share[p.id])) or []
                self._send(problem, jobs)

    def _send(self, problem: Problem, jobs: Sequence[RefinementJob]) -> None:
        for index, job in enumerate(jobs):
            worker = self.dispatcher.submit(job, avoid=problem.state.avoid(job))
            if worker is None:
                for unsent in jobs[index:]:
                    problem.state.release(unsent)
                return
            self._owner[job.job_id] = problem
            self._warmed.add((worker, job.scene_digest))

    def _warm_up(self) -> None:
        # Also problems still in their root solve: the worlds build meanwhile.
        running = sorted((p for p in self._active if p.state.status == "running"),
                         key=lambda p: (-p.priority, p.seq))
        for worker in self.dispatcher.idle_workers():
            for problem in running:
                if (worker, problem.state.instance.scene.digest()) in self._warmed:
                    continue
                job = problem.state.warm_up_job(worker)
                if self.dispatcher.submit(job, worker_id=worker) is not None:
                    self._warmed.add((worker, job.scene_digest))
                    self._warm_ups.add(job.job_id)
                break

    def _publish(self) -> list[tuple[Problem, CoverageSnapshot]]:
        workers = self.dispatcher.worker_count()
        out = []
        for problem in self._active:
            snap = self._guarded(problem, lambda p=problem: p.state.publish(workers))
            if snap is None and problem.state.finished and (
                    problem.last is None or problem.last.status != problem.state.status):
                snap = problem.state.publish(workers)  # it failed while publishing: say so
            if snap is not None:
                problem.last = snap
                out.append((problem, snap))
                if self.listener is not None:
                    self.listener.snapshot(problem, snap)
        for problem in [p for p in self._active if p.state.finished]:
            self._active.remove(problem)
            self._routed.pop(problem.id, None)
            if self.listener is not None:
                self.listener.finished(problem)
        if self.listener is not None:
            self.listener.tick()
        return out


def fair_share(problems: Sequence[Problem], demand: dict[str, int], workers: int) -> dict[str, int]:
    """How many of ``workers`` idle workers each problem gets: one at a time to the problem with
    the fewest jobs in flight (plus those already given) per unit of priority among those whose
    ``demand`` is not met (ties: the earliest submitted)."""
    given = {p.id: 0 for p in problems}
    for _ in range(workers):
        wanting = [p for p in problems if given[p.id] < demand.get(p.id, 0)]
        if not wanting:
            break
        chosen = min(wanting, key=lambda p: ((len(p.state.leases) + given[p.id]) / p.priority,
                                            p.seq))
        given[chosen.id] += 1
    return {k: v for k, v in given.items() if v}
