"""The embedded default of the design: one coordinator, its zenoh session, and local worker
processes that join it on loopback exactly as workers of other machines would.

:func:`run_solve` is the one code path of ``stamp solve`` and the benchmarks: it opens the
coordinator's session on a free loopback endpoint (or ``listen``), starts ``workers`` local
worker processes (``coordinator.local_workers``) and solves one problem.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from common.link_security import NO_SECURITY, LinkSecurity
from common.problem import ProblemInstance
from coordinator.solve_types import SolveOptions

if TYPE_CHECKING:
    from coordinator.solve_state import SolveState

log = logging.getLogger(__name__)


class Progress(Protocol):
    """What shows a solve's progress (the CLI's progress line)."""

    def update(self, snap: Any, final: bool = False) -> None: ...


def local_endpoint(listen: str) -> str:
    """Where a local worker connects to reach a coordinator listening on ``listen`` (an
    all-interfaces address means loopback)."""
    proto, _, address = listen.partition("/")
    host, _, port = address.rpartition(":")
    if host in ("0.0.0.0", "[::]", ""):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"


def run_solve(instance: ProblemInstance, options: SolveOptions, *, workers: int,
              connect: Sequence[str] = (), listen: Sequence[str] = (),
              security: LinkSecurity = NO_SECURITY,
              progress: Progress | None = None, log_dir: Path | None = None,
              on_snapshot: Callable[[Any, Any], None] | None = None,
              ) -> tuple[dict[str, Any], SolveState]:
    """Solve ``instance`` with ``workers`` local worker processes over zenoh on loopback (and
    whatever joins through ``connect``), through the scheduler with this one problem; returns
    the summary and the finished solve. ``on_snapshot(snapshot, local_workers)`` sees every
    snapshot (and the local workers, for fault injection). A ``KeyboardInterrupt`` (Ctrl-C)
    cancels the solve: the summary and the solve are what was refined so far.
    :class:`~common.transport.EndpointError` for an endpoint that is not one or cannot be
    bound; :class:`~common.link_security.LinkSecurityError` for TLS or credential options that
    cannot work (``security`` is this side's, and local workers connect with it)."""
    from common.transport import free_tcp_endpoint, open_session, warn_if_unanswered
    from coordinator.local_workers import LocalWorkers

    endpoints = list(listen) or [free_tcp_endpoint()]
    if workers:
        security.check_local_workers()
    with ExitStack() as stack:
        session = stack.enter_context(open_session(endpoints, list(connect), security=security))
        timer = warn_if_unanswered(session, connect, log)
        if timer is not None:
            stack.callback(timer.cancel)
        local = None
        if workers:  # first: they start up while the scheduler is imported and the problem set up
            local = stack.enter_context(LocalWorkers(
                local_endpoint(endpoints[0]), workers, log_dir=log_dir,
                worker_arguments=security.worker_arguments()))
        from coordinator.scheduler import Scheduler
        from coordinator.worker_pool import WorkerPool

        pool = WorkerPool(session)  # sees the workers that joined before it (history)
        stack.callback(pool.close)
        scheduler = Scheduler(pool)
        problem = scheduler.submit(instance, options)
        snap = None
        try:
            for snap in scheduler.follow(problem.id):
                if on_snapshot is not None:
                    on_snapshot(snap, local)
                if progress is not None:
                    progress.update(snap)
        except KeyboardInterrupt:  # Ctrl-C: what was refined so far, status cancelled
            problem.state.cancel()
            snap = problem.state.snapshot(len(pool.workers()))
        if progress is not None and snap is not None:
            progress.update(snap, final=True)
        summary = problem.state.summary(len(pool.workers()))
        summary["jobs"]["foreign"] = scheduler.foreign  # another coordinator's answers heard
        return summary, problem.state
