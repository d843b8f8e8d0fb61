"""The abstract planner running beside the coordinator's loop, so the loop stays responsive
(accepts results, dispatches jobs, publishes coverage) while the SSP solver replans.

Requests go in with :meth:`BackgroundPlanner.replan` / :meth:`BackgroundPlanner.explore` and come
out of :meth:`BackgroundPlanner.poll` as :class:`PlanReady`, in order. One thread runs every solve:
the solvers keep tables across calls and are not thread-safe. The solver is pure Python, so it
shares the interpreter lock with the loop; the loop still gets its turns (the interpreter switches
threads every few milliseconds), it only runs slower while a solve is in progress.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from dataclasses import dataclass

from coordinator.abstract_model import AbstractModel, Plan

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlanRequest:
    """Plan from a DAG node's state (``action`` set: take it first, then follow the solver)."""

    prg_id: int
    dag_node: int
    state: int
    steps_left: int | None
    action: int | None = None
    deadline: float = math.inf
    """``time.perf_counter()`` value by which the solve must end (the solve's time limit)."""


@dataclass(frozen=True)
class PlanReady:
    """A request's answer: the plan, or the error the solver raised."""

    request: PlanRequest
    plan: Plan | None
    error: str | None = None


class BackgroundPlanner:
    """One solver thread for one problem (see the module docstring). Close it when done."""

    def __init__(self, model: AbstractModel) -> None:
        self.model = model
        self._requests: queue.SimpleQueue[PlanRequest | None] = queue.SimpleQueue()
        self._ready: queue.SimpleQueue[PlanReady] = queue.SimpleQueue()
        self._pending = 0
        self._thread = threading.Thread(target=self._run, name="stamp-planner", daemon=True)
        self._thread.start()

    @property
    def pending(self) -> int:
        """Requests not yet collected by :meth:`poll`."""
        return self._pending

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
                budget = max(request.deadline - time.perf_counter(), 1e-3)
                if request.action is None:
                    plan = self.model.solve(request.state, request.steps_left, budget)
                else:
                    plan = self.model.explore_plan(request.state, request.steps_left,
                                                   request.action, budget)
                self._ready.put(PlanReady(request, plan))
            except Exception as exc:  # a solver or domain error must reach the loop, not vanish
                log.exception("planning from DAG node %d failed", request.dag_node)
                self._ready.put(PlanReady(request, None, f"{type(exc).__name__}: {exc}"))

    def close(self) -> None:
        """Stop the thread after the request in progress (it is a daemon: exit never waits)."""
        self._requests.put(None)
        self._thread.join(timeout=0.1)
