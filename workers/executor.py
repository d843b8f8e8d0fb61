"""Where a worker runs its jobs: a child process, under a watchdog that enforces each job's time
budget and survives anything the job does.

A refinement can hang inside native code (OMPL, PyBullet: no Python signal reaches it) or kill
its process (a segfault, an abort). The worker's own process (``workers.service``: the zenoh
session, the liveliness token) therefore never runs one: an :class:`Executor` hands each job to
a long-lived child that holds the world cache, and waits for its answer at most the job's
``budget.max_time`` plus :data:`GRACE_S`. Then:

- an answer in time is returned as it is;
- no answer in time: the child is killed and a fresh one started; the job is answered
  ``timeout`` with a reason saying the executor was stopped past its budget (the coordinator
  hears within budget + grace, not after its own, longer, deadline);
- the child died (a signal or an exit): a fresh one is started and the job is answered
  ``crashed`` with how it died. The coordinator counts crashes per node (``SolveState``): a
  node whose refinement crashed workers :data:`coordinator.solve_state.MAX_CRASHES` times is
  given up on (a poison job), and the other workers are tried first meanwhile.

The child (:func:`child_main`) imports the simulator and every refiner library first and says
which loaded; it exits when its parent is gone. A restart costs a fresh world cache (the pool
sends scenes again to a worker whose answers no longer list them).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from multiprocessing.connection import Connection

import msgpack

from common.refinement import RefinementFailure, RefinementJob, RefinementResult, WireFormatError
from common.transport import check_worker_id

log = logging.getLogger(__name__)

GRACE_S = 0.5
"""Seconds a job may run past its ``budget.max_time`` (answering, the pipe) before the
watchdog stops it."""
START_TIMEOUT_S = 120.0
"""How long a child may take to import the simulator and the refiners."""


def error_result(job_id: str, attempt: int, reason: str, time_s: float = 0.0,
                 scenes: tuple[str, ...] = (), status: str = "failed") -> RefinementResult:
    """The answer to a job the worker could not run: ``failed`` (or ``status``), depth
    ``None``, no facts, the reason starting ``worker error:``."""
    return RefinementResult(
        job_id=job_id,
        attempt=attempt,
        status=status,  # type: ignore[arg-type]
        concretizations=(),
        failure=RefinementFailure(None, (), f"worker error: {reason}"),
        time_s=time_s,
        scenes=scenes,
    )


@dataclass(frozen=True)
class JobIdentity:
    """Who a job payload is from, how to answer it and how long it may take, read even from a
    payload that is not a valid job."""

    job_id: str
    attempt: int
    reply_to: str
    max_time: float = 30.0


def job_identity(payload: bytes) -> JobIdentity | None:
    """The job id, attempt and coordinator of a job payload (``reply_to`` empty when it has no
    usable one); ``None`` when it has no job id."""
    try:
        data = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:  # noqa: BLE001 - a payload that does not unpack has no identity
        return None
    if not (isinstance(data, dict) and isinstance(data.get("job_id"), str)):
        return None
    reply_to = data.get("reply_to")
    if not isinstance(reply_to, str) or not _valid_id(reply_to):
        reply_to = ""
    attempt = data.get("attempt", 0)
    budget = data.get("budget")
    max_time = budget.get("max_time") if isinstance(budget, dict) else None
    if not isinstance(max_time, int | float) or not max_time > 0:
        max_time = JobIdentity.max_time
    return JobIdentity(data["job_id"], attempt if isinstance(attempt, int) else 0, reply_to,
                       float(max_time))


def _valid_id(text: str) -> bool:
    try:
        check_worker_id(text)
    except ValueError:
        return False
    return True



# -- the child ------------------------------------------------------------------------------------


def warm_up() -> tuple[str, ...]:
    """Import the simulator and every known refiner library now, so that the first job does not
    pay for it; return the names of the libraries that imported. A library that fails to import
    is logged and left out (a job naming it gets a worker error)."""
    import importlib

    from workers.quiet_import import import_pybullet
    from workers.world_cache import known_refiners

    try:
        import_pybullet()
    except ImportError as exc:
        log.warning("PyBullet is not installed (pip install 'stamp[worker]'): %s", exc)
        return ()
    from workers import ompl_support

    ompl_support.set_ompl_log_level("error")
    loaded = []
    for name, target in sorted(known_refiners().items()):
        try:
            importlib.import_module(target.partition(":")[0])
        except Exception as exc:  # noqa: BLE001 - one broken plugin must not stop the worker
            log.warning("refiner library %s (%s) does not import: %s", name, target, exc)
        else:
            loaded.append(name)
    return tuple(loaded)


def _connect_spare() -> None:
    try:
        from workers.world import connect_spare
    except ImportError:  # no PyBullet here: the jobs say so
        return
    connect_spare()


def handle_job(payload: bytes, world_cache) -> RefinementResult | None:
    """The result to answer a job payload with, or ``None`` when there is no one to answer
    (the payload has no job id). Never raises an ``Exception``: a job that cannot be run is
    answered with a worker error (an unexpected refiner exception also releases the cached
    worlds, so the next job starts from freshly built ones)."""
    from workers.refine_path import JobError, refine_path
    from workers.world_cache import MissingScene, UnknownDomainError

    started = time.perf_counter()
    try:
        job = RefinementJob.from_msgpack(payload)
    except WireFormatError as exc:
        identity = job_identity(payload)
        if identity is None:
            log.warning("dropped a job payload that is not a refinement job: %s", exc)
            return None
        log.warning("job %s (attempt %d): unreadable: %s", identity.job_id, identity.attempt,
                    exc)
        return error_result(identity.job_id, identity.attempt, f"unreadable job: {exc}")
    try:
        return refine_path(job, world_cache)
    except MissingScene as exc:
        log.info("job %s (attempt %d): %s; asking for it", job.job_id, job.attempt, exc)
        return RefinementResult(job.job_id, job.attempt, "missing-scene", (),
                                RefinementFailure(None, (), str(exc)),
                                scenes=world_cache.digests())
    except Exception as exc:  # noqa: BLE001 - a job must never take the worker down
        expected = isinstance(exc, JobError | UnknownDomainError)
        log.warning("job %s (attempt %d) could not be run: %s\n%s", job.job_id, job.attempt, exc,
                    traceback.format_exc().rstrip())
        if not expected:
            log.warning("releasing the cached worlds after an unexpected refiner error")
            try:
                world_cache.close()
            except Exception:  # noqa: BLE001 - a world that does not let go is dropped anyway
                log.warning("releasing the cached worlds failed", exc_info=True)
        return error_result(job.job_id, job.attempt, f"{type(exc).__name__}: {exc}",
                            time.perf_counter() - started, world_cache.digests())


def child_main(connection: Connection, parent_pid: int, log_level: int) -> None:
    """The child's loop: warm up, say which refiner libraries loaded, then answer every job
    payload with a result payload (``b""``: no one to answer), until the pipe closes or the
    parent is gone."""
    logging.basicConfig(level=log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the supervisor decides when to stop
    from workers.ompl_support import silence_exit_leak_report
    from workers.world_cache import WorldCache

    silence_exit_leak_report()

    def watch_parent() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=watch_parent, name="parent", daemon=True).start()
    connection.send(warm_up())
    _connect_spare()  # for the first world, while the worker joins
    with WorldCache() as cache:
        while True:
            try:
                payload = connection.recv_bytes()
            except (EOFError, OSError):
                return
            result = handle_job(payload, cache)
            connection.send_bytes(b"" if result is None else result.to_msgpack())


# -- the supervisor's side ------------------------------------------------------------------------


class Executor:
    """The worker's child process and its watchdog (see the module docstring). Start it with
    :meth:`start`, run jobs with :meth:`run`, stop it with :meth:`close`."""

    def __init__(self) -> None:
        self._process: multiprocessing.process.BaseProcess | None = None
        self._connection: Connection | None = None
        self._warming = False
        self.refiners: tuple[str, ...] = ()
        self.restarts = 0

    def start(self, fork: bool = False) -> None:
        """Start the child without waiting for it (:meth:`ready` waits). ``fork``: fork this
        process (0.1 s quicker than a fresh interpreter), which only a process with no other
        thread and no zenoh loaded yet may do; restarts always start a fresh interpreter."""
        if fork and (threading.active_count() > 1 or "zenoh" in sys.modules):
            fork = False
        context = multiprocessing.get_context("fork" if fork else "spawn")
        ours, theirs = context.Pipe()
        self._process = context.Process(
            target=child_main, args=(theirs, os.getpid(), logging.getLogger().level),
            name="stamp-executor", daemon=True)
        self._process.start()
        theirs.close()
        self._connection = ours
        self._warming = True

    def ready(self, timeout: float = START_TIMEOUT_S) -> tuple[str, ...]:
        """Wait for the child's warm-up; the refiner libraries it loaded (``RuntimeError`` if
        it died or took too long)."""
        assert self._connection is not None and self._process is not None
        if not self._warming:
            return self.refiners
        if not self._connection.poll(timeout):
            raise RuntimeError(f"the executor did not start within {timeout:g} s")
        try:
            self.refiners = tuple(self._connection.recv())
        except EOFError:
            raise RuntimeError(f"the executor died while starting (exit code "
                               f"{self._process.exitcode})") from None
        self._warming = False
        return self.refiners

    def run(self, payload: bytes, job_id: str, attempt: int,
            max_time: float) -> RefinementResult | None:
        """The child's answer to a job payload, or the watchdog's when it overran
        ``max_time`` + :data:`GRACE_S` or killed the child (a fresh child then takes over)."""
        self.ready()  # a child restarted after the last job may still be warming up
        assert self._connection is not None and self._process is not None
        started = time.perf_counter()
        limit = max_time + GRACE_S
        gone = False
        try:
            self._connection.send_bytes(payload)
            if self._connection.poll(limit):
                data = self._connection.recv_bytes()
                return RefinementResult.from_msgpack(data) if data else None
        except (EOFError, OSError):
            gone = True  # the pipe closed: the child died, how is in its exit code
            self._process.join(timeout=5.0)
        elapsed = time.perf_counter() - started
        if not gone and self._process.is_alive():
            log.warning("job %s ran past its budget of %g s: stopping the executor", job_id,
                        max_time)
            self._restart()
            return error_result(job_id, attempt, f"the job ran past its budget of {max_time:g} s "
                                                 f"and was stopped after {elapsed:.1f} s (stuck "
                                                 f"in native code?); the executor was restarted",
                                elapsed, status="timeout")
        code = self._process.exitcode
        how = (f"signal {signal.Signals(-code).name}" if code is not None and code < 0
               else f"exit code {code}")
        log.warning("job %s crashed the executor (%s): restarting it", job_id, how)
        self._restart()
        return error_result(job_id, attempt, f"the refinement crashed the worker's executor "
                                             f"({how}); it was restarted", elapsed,
                            status="crashed")

    def _restart(self) -> None:
        """A fresh child, warming up while the answer goes out (the next job waits for it)."""
        self._stop()
        self.restarts += 1
        self.start()

    def _stop(self) -> None:
        if self._connection is not None:
            self._connection.close()
            self._connection = None
        if self._process is not None:
            if self._process.is_alive():
                self._process.kill()
            self._process.join(timeout=5.0)
            self._process = None

    def close(self) -> None:
        """Stop the child (the job in progress, if any, is abandoned)."""
        self._stop()
