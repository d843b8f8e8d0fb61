"""The service's moving parts, wired: the coordinator's zenoh session, the worker pool, local
worker processes, the scheduler in its own thread, the SQLite store and the problem hub.

:class:`Service` is what ``stamp serve`` runs behind the HTTP layer (``coordinator.api``), and
what the routes call. The scheduler's thread owns the pool and every solve; the routes reach
them only through :meth:`~coordinator.scheduler.Scheduler.call_soon` (policies, workers,
submitting, cancelling) or read the hub's records. Starting restores every stored problem:
ended ones keep their summary, timeline and policy, unfinished ones are queued again.
"""

from __future__ import annotations

import concurrent.futures
import json
import logging
import secrets
import threading
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common.link_security import NO_SECURITY, LinkSecurity
from common.policy_file import policy_from_plain, policy_to_plain
from coordinator.policy_export import policy_file
from coordinator.scheduler import Scheduler
from coordinator.service import executions as ex
from coordinator.service.hub import ProblemHub
from coordinator.service.requests import RequestError, Solvable, instantiate
from coordinator.store import ProblemStore

log = logging.getLogger(__name__)

CALL_TIMEOUT_S = 30.0
"""How long a route waits for the scheduler's thread to run what it asked."""


class NotFound(LookupError):
    """No such problem."""


class Conflict(RuntimeError):
    """The problem is not in a state that allows this (the message says which)."""


class Unavailable(RuntimeError):
    """The scheduler's thread did not answer in time (it is stuck or stopping)."""


POLL_S = 0.05
"""How often a waiting execution looks whether it may go on."""


@dataclass(frozen=True)
class ServiceConfig:
    """How the service runs: the database file, zenoh endpoints to listen on (workers connect
    there) and to connect to (a router), local worker processes, problems solved at once,
    where local workers log, and the links' TLS files and credentials."""

    db: Path = Path("stamp.db")
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    workers: int = 0
    max_active: int | None = 8
    log_dir: Path | None = None
    namespace: str = "stamp"
    security: LinkSecurity = NO_SECURITY


class Service:
    """The running service (see the module docstring). :meth:`start` it, :meth:`stop` it."""

    def __init__(self, config: ServiceConfig) -> None:
        self.config = config
        self.store: ProblemStore | None = None
        self.hub: ProblemHub | None = None
        self.scheduler: Scheduler | None = None
        self.pool: Any = None
        self._stack = ExitStack()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._scenes: dict[str, dict[str, Any]] = {}
        self.executions = ex.Executions()

    # -- life cycle -----------------------------------------------------------------------------

    def start(self) -> None:
        """Open the store (``StoreError``), the zenoh session (``EndpointError`` when an
        endpoint is not one or cannot be bound, ``LinkSecurityError`` for security options that
        cannot work), start local workers and the scheduler, and restore the stored problems."""
        from common.transport import open_session, warn_if_unanswered
        from coordinator.embedded import local_endpoint
        from coordinator.local_workers import LocalWorkers
        from coordinator.worker_pool import WorkerPool

        config = self.config
        if config.workers:
            config.security.check_local_workers()
        try:
            self.store = ProblemStore(config.db)
            self.hub = ProblemHub(self.store, on_stored=self._forget)
            self._stack.callback(self.hub.close)
            session = self._stack.enter_context(open_session(
                list(config.listen), list(config.connect), security=config.security))
            timer = warn_if_unanswered(session, config.connect, log)
            if timer is not None:
                self._stack.callback(timer.cancel)
            self.pool = WorkerPool(session, config.namespace)
            self._stack.callback(self.pool.close)
            if config.workers:
                self._stack.enter_context(LocalWorkers(
                    local_endpoint(config.listen[0]), config.workers,
                    namespace=config.namespace, log_dir=config.log_dir,
                    worker_arguments=config.security.worker_arguments()))
            self.scheduler = Scheduler(self.pool, max_active=config.max_active, listener=self.hub)
            self._restore()
            self._thread = threading.Thread(target=self._serve, name="stamp-scheduler",
                                            daemon=True)
            self._thread.start()
        except BaseException:
            self._stack.close()
            raise

    def _serve(self) -> None:
        assert self.scheduler is not None
        try:
            self.scheduler.serve(self._stop)
        except Exception:  # noqa: BLE001 - logged; readyz then says the service is not ready
            log.exception("the scheduler stopped")

    def stop(self) -> None:
        """Stop the scheduler, the local workers and the session; wait for the writes queued."""
        self._stop.set()
        if self.pool is not None:
            self.pool.wake()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        self._stack.close()

    @property
    def ready(self) -> bool:
        """Whether problems are being scheduled (the scheduler's thread runs)."""
        return self._thread is not None and self._thread.is_alive() and not self._stop.is_set()

    def _restore(self) -> None:
        assert self.store is not None and self.hub is not None and self.scheduler is not None
        for stored in self.store.all():
            record = self.hub.load(stored)
            if record.ended:
                continue
            try:
                solvable = instantiate(stored.request)
            except RequestError as exc:
                self.hub.fail(stored.id, f"the stored request no longer builds: {exc}")
                continue
            self._enqueue(stored.id, solvable)
            log.info("problem %s queued again after a restart", stored.id)

    def _enqueue(self, problem_id: str, solvable: Solvable) -> None:
        """Hand a problem to the scheduler (in its thread: run it through ``call_soon``, or
        before the thread starts)."""
        assert self.scheduler is not None and self.hub is not None
        self._scenes[problem_id] = solvable.instance.scene.to_plain()
        problem = self.scheduler.submit(solvable.instance, solvable.options,
                                        problem_id=problem_id)
        self.hub.attach(problem)

    def _forget(self, problem_id: str) -> None:
        assert self.scheduler is not None
        self.scheduler.call_soon(lambda: self.scheduler.forget(problem_id))

    def _call(self, fn):
        """``fn()``, run in the scheduler's thread; :class:`Unavailable` after
        :data:`CALL_TIMEOUT_S`."""
        assert self.scheduler is not None
        if not self.ready:
            raise Unavailable("the scheduler is not running")
        try:
            return self.scheduler.call_soon(fn).result(timeout=CALL_TIMEOUT_S)
        except concurrent.futures.TimeoutError:
            raise Unavailable(f"the scheduler did not answer within {CALL_TIMEOUT_S:g} s") from None

    # -- what the routes call -------------------------------------------------------------------

    def submit(self, request: dict[str, Any]) -> dict[str, Any]:
        """Check, store and queue a problem; its view. :class:`RequestError` naming the
        field when the domain refuses the request."""
        assert self.hub is not None
        solvable = instantiate(request)
        problem_id = secrets.token_hex(5)
        self.hub.create(problem_id, request)
        self._call(lambda: self._enqueue(problem_id, solvable))
        view = self.hub.view(problem_id)
        assert view is not None
        return view

    def view(self, problem_id: str) -> dict[str, Any]:
        assert self.hub is not None
        view = self.hub.view(problem_id)
        if view is None:
            raise NotFound(problem_id)
        return view

    def cancel(self, problem_id: str) -> dict[str, Any]:
        """Cancel a problem that has not ended (:class:`Conflict` if it has)."""
        assert self.hub is not None and self.scheduler is not None
        record = self.hub.get(problem_id)
        if record is None:
            raise NotFound(problem_id)
        if record.ended or not self._call(lambda: self._cancel(problem_id)):
            raise Conflict(f"problem {problem_id} has already ended ({record.status})")
        # The scheduler publishes the end at the end of the turn that cancelled it.
        deadline = time.monotonic() + CALL_TIMEOUT_S
        while not record.ended and time.monotonic() < deadline:
            time.sleep(0.002)
        return self.view(problem_id)

    def _cancel(self, problem_id: str) -> bool:
        assert self.scheduler is not None
        try:
            return self.scheduler.cancel(problem_id)
        except KeyError:
            return False

    def policy(self, problem_id: str) -> bytes:
        """The problem's policy file as JSON: the refined part so far while it runs, the final
        one once it has ended (:class:`Conflict` when there is none yet)."""
        assert self.hub is not None and self.store is not None
        record = self.hub.get(problem_id)
        if record is None:
            raise NotFound(problem_id)
        state = record.state
        if state is not None and state.dag is not None:
            policy = self._call(lambda: policy_file(state))
            return json.dumps(policy_to_plain(policy)).encode()
        if record.stored and record.has_policy:
            stored = self.store.policy(problem_id)
            if stored is not None:
                return stored
        raise Conflict(f"problem {problem_id} has no policy yet ({record.status})")

    def workers(self) -> list[dict[str, Any]]:
        assert self.scheduler is not None
        return self._call(self.scheduler.worker_rows)

    def scene(self, problem_id: str) -> dict[str, Any]:
        """The problem's scene as plain data (``common.scene.Scene.to_plain``)."""
        assert self.hub is not None
        record = self.hub.get(problem_id)
        if record is None:
            raise NotFound(problem_id)
        scene = self._scenes.get(problem_id)
        if scene is None:
            try:
                scene = instantiate(record.request).instance.scene.to_plain()
            except RequestError as exc:
                raise Conflict(f"problem {problem_id}: its scene cannot be rebuilt: {exc}")
            self._scenes[problem_id] = scene
        return scene

    # -- executions (``coordinator.service.executions``) -----------------------------------------

    def open_execution(self, problem_id: str, start_at: float, whole_policy: bool
                       ) -> dict[str, Any]:
        """A new execution of a problem's policy (:class:`Conflict` when it has none and will
        have none: it ended without one)."""
        assert self.hub is not None and self.store is not None
        record = self.hub.get(problem_id)
        if record is None:
            raise NotFound(problem_id)
        state, policy = record.state, None
        if state is None:
            stored = self.store.policy(problem_id) if record.stored and record.has_policy else None
            if stored is None:
                raise Conflict(f"problem {problem_id} has no policy to execute ({record.status})")
            policy = policy_from_plain(json.loads(stored), f"problem {problem_id}")
        execution = self.executions.open(problem_id, start_at, whole_policy, state, policy)
        return execution.to_plain()

    def execution(self, eid: str) -> ex.Execution:
        execution = self.executions.get(eid)
        if execution is None:
            raise NotFound(eid)
        return execution

    def _on_policy(self, execution: ex.Execution, fn):
        """``fn()`` where the execution's policy may be read: in the scheduler's thread while
        its solve runs (then its problem's focus is set again), here once it has ended."""
        state = execution.state
        if state is None or state.finished:
            return fn()

        def run():
            result = fn()
            state.focus = ex.focus_of(self.executions.of_problem(execution.problem))
            state.focus_expires = time.monotonic() + ex.IDLE_S
            return result

        execution.touched = time.time()
        return self._call(run)

    def execution_next(self, eid: str, wait: float) -> dict[str, Any]:
        """The execution's next step, waiting up to ``wait`` seconds while it is ``waiting``."""
        execution = self.execution(eid)
        deadline = time.monotonic() + wait
        with execution.lock:
            while True:
                answer = self._on_policy(execution, lambda: ex.step(execution))
                if answer["status"] != "waiting" or time.monotonic() >= deadline:
                    return answer
                time.sleep(POLL_S)

    def close_execution(self, eid: str) -> dict[str, Any]:
        """End an execution (the robot stops); its problem's refinement is no longer held to
        its branch. Closing one that has ended changes nothing."""
        execution = self.execution(eid)
        with execution.lock:
            if execution.status != "done":
                self._on_policy(execution, lambda: ex.close(execution))
        return execution.to_plain()

    def execution_observe(self, eid: str, outcome: str, wait: float) -> dict[str, Any]:
        """Report the outcome the robot observed (``ex.ExecutionError`` if the execution cannot
        take it); the next step from where it leads."""
        execution = self.execution(eid)
        with execution.lock:
            self._on_policy(execution, lambda: ex.observe(execution, outcome))
        return self.execution_next(eid, wait)
