"""The abstract planner running beside the coordinator's loop, so the loop stays responsive
(accepts results, dispatches jobs, publishes coverage, serves every other problem) while one
problem's model is grounded and solved.

Requests go in with :meth:`BackgroundPlanner.root` (ground the problem, then solve from its
initial state), :meth:`BackgroundPlanner.replan` and :meth:`BackgroundPlanner.explore`, each with
a deadline, and come out of :meth:`BackgroundPlanner.poll` as :class:`PlanReady`, in order;
``notify`` is called (in the planner's thread) whenever an answer is ready, so a waiting loop can
wake. One thread per problem runs all of its solves: the solvers keep tables across calls and
are not thread-safe. The solver is pure Python, so it shares the interpreter lock with the loop;
the loop still gets its turns (the interpreter switches threads every few milliseconds), it only
runs slower while a solve is in progress.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from coordinator.abstract_model import AbstractModel, Plan
from coordinator.ssp import SolverTimeout

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlanRequest:
    """Plan from a DAG node's state (``action`` set: take it first, then follow the solver);
    ``root``: ground the problem first and plan from its initial state with a growing horizon
    (the other fields are then unused)."""

    prg_id: int
    dag_node: int
    state: int
    steps_left: int | None
    action: int | None = None
    deadline: float = math.inf
    """``time.perf_counter()`` value by which the solve must end (the solve's time limit)."""
    root: bool = False


@dataclass(frozen=True)
class PlanReady:
    """A request's answer: the plan, or the error the solver raised (``timeout``: it was
    :class:`~coordinator.ssp.SolverTimeout`, the deadline)."""

    request: PlanRequest
    plan: Plan | None
    error: str | None = None
    timeout: bool = False


class BackgroundPlanner:
    """One solver thread for one problem (see the module docstring). Close it when done.

    ``model``: the problem's abstract model, or a function that builds it (grounding), called in
    the planner's thread by the first :meth:`root` request; :attr:`model` holds it once built.
    """

    def __init__(self, model: AbstractModel | Callable[[], AbstractModel],
                 notify: Callable[[], None] | None = None) -> None:
        self.model: AbstractModel | None = model if isinstance(model, AbstractModel) else None
        self._build = None if isinstance(model, AbstractModel) else model
        self._notify = notify
        self._requests: queue.SimpleQueue[PlanRequest | None] = queue.SimpleQueue()
        self._ready: queue.SimpleQueue[PlanReady] = queue.SimpleQueue()
        self._pending = 0
        self._thread = threading.Thread(target=self._run, name="stamp-planner", daemon=True)
        self._thread.start()

    @property
    def pending(self) -> int:
        """Requests not yet collected by :meth:`poll`."""
        return self._pending

    def root(self, deadline: float = math.inf) -> None:
        """Ground the problem (if it is not yet) and solve from its initial state."""
        self._submit(PlanRequest(0, 0, 0, None, None, deadline, root=True))

    def replan(self, prg_id: int, dag_node: int, state: int, steps_left: int | None,
               deadline: float = math.inf) -> None:
        self._submit(PlanRequest(prg_id, dag_node, state, steps_left, None, deadline))

    def explore(self, prg_id: int, dag_node: int, state: int, steps_left: int | None,
                action: int, deadline: float = math.inf) -> None:
        self._submit(PlanRequest(prg_id, dag_node, state, steps_left, action, deadline))

    def _submit(self, request: PlanRequest) -> None:
        self._pending += 1
        self._requests.put(request)

    def poll(self) -> list[PlanReady]:
        """The answers ready now (never blocks)."""
        out = []
        while True:
            try:
                out.append(self._ready.get_nowait())
            except queue.Empty:
                break
        self._pending -= len(out)
        return out

    def _run(self) -> None:
        while True:
            request = self._requests.get()
            if request is None:
                return
            try:
                self._ready.put(PlanReady(request, self._solve(request)))
            except SolverTimeout as exc:
                self._ready.put(PlanReady(request, None, str(exc), timeout=True))
            except Exception as exc:  # a solver or domain error must reach the loop, not vanish
                log.exception("planning from DAG node %d failed", request.dag_node)
                self._ready.put(PlanReady(request, None, f"{type(exc).__name__}: {exc}"))
            if self._notify is not None:
                self._notify()

    def _solve(self, request: PlanRequest) -> Plan:
        if request.root and self.model is None:
            assert self._build is not None
            self.model = self._build()
        model = self.model
        assert model is not None, "a replan before the root request"
        budget = max(request.deadline - time.perf_counter(), 1e-3)
        if request.root:
            return model.solve_growing(model.init, budget)
        if request.action is None:
            return model.solve(request.state, request.steps_left, budget)
        return model.explore_plan(request.state, request.steps_left, request.action, budget)

    def close(self) -> None:
        """Stop the thread after the request in progress (it is a daemon: exit never waits)."""
        self._requests.put(None)
        self._thread.join(timeout=0.1)
