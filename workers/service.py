"""The worker process: receive refinement jobs over zenoh, refine them, answer with the results.

``stamp worker --connect tcp/HOST:PORT`` (:func:`run_worker`) joins a coordinator. The worker:

1. imports its refiner libraries (PyBullet, OMPL) before joining, so that a worker the
   coordinator sees is ready to work;
2. opens a zenoh client session connecting to the given endpoints (the coordinator's, or a
   router's: :func:`common.transport.session_config`); it keeps retrying until one answers, and
   the session reconnects by itself if the coordinator restarts;
3. declares a subscriber on its job key, a queryable on its info key, then its liveliness token
   (see :mod:`common.transport` for the keys);
4. loops: takes the next job, holds a ``busy`` liveliness token naming the job's coordinator
   while it runs :func:`workers.refine_path.refine_path` with its
   :class:`~workers.world_cache.WorldCache`, and puts the result on that coordinator's result
   key (``reply_to``). A worker holds one job at a time, whichever coordinator sent it: a job
   that comes while it holds one is answered ``busy`` at once and not run.

Threads. OMPL's ``solve()`` and PyBullet hold the GIL, so no Python code runs in zenoh's
threads here: jobs and info queries arrive in zenoh FIFO channels, and two small reader threads
(blocked in the channels' ``recv`` without the GIL) hand jobs to the main thread through a queue
and answer info queries. Refinement runs in the calling thread.

Failures never end the worker: a job payload that does not decode, or a job that cannot be run
(:class:`~workers.refine_path.JobError`, an unknown refiner library, any exception from a
refiner) is answered with a ``failed`` result whose failure has depth ``None``, no facts and a
reason starting ``worker error:`` (the traceback is logged at WARNING); a payload without a
readable job id is logged and dropped. After an unexpected refiner exception the cached worlds are
released, so the next job starts from a freshly built world. A job naming a scene this worker
does not hold, without carrying it, is answered ``missing-scene`` (the coordinator sends it again
with the scene). Every answer lists the scenes the worker holds; one larger than
:data:`MAX_ANSWER_BYTES` is replaced by a ``worker error`` that says so.

Losing the link. When the session's last link closes (the network went away for longer than
the lease, or the coordinator or router stopped), the worker drops that session and opens a new
one, which waits until an endpoint answers and joins again with a new zenoh id. zenoh would
reconnect the old session by itself, but under the same id, which can race with the other
side's teardown of that id's old transport (zenoh issue 1886, open); a new id has nothing to
race with. The old session is closed in the background, for at most :data:`CLOSE_LOST_S`.

Stopping: SIGTERM or SIGINT (when :func:`run_worker` runs in the main thread), the ``stop`` event,
or the ``parent_pid`` process going away. A signal ends the wait for a job, or the job in
progress, at once: that job is abandoned (the coordinator sees the liveliness token go and
reports it lost); the session is closed, the exit code is 0.

Output: nothing on stdout; logging goes to stderr. PyBullet's "pybullet build time" line is kept
off stderr while it is imported, and nanobind's exit-time leak report is silenced
(:func:`workers.ompl_support.silence_exit_leak_report`); OMPL logs errors only.
"""

from __future__ import annotations

import logging
import os
import queue
import signal
import socket
import threading
import time
from collections.abc import Callable, Sequence

import zenoh

from common.link_security import NO_SECURITY, LinkSecurity
from common.refinement import PROTOCOL_VERSION, RefinementFailure, RefinementResult
from common.transport import (
    DEFAULT_NAMESPACE,
    MAX_ANSWER_BYTES,
    Keys,
    WorkerHello,
    check_endpoints,
    check_worker_id,
    new_worker_id,
    session_config,
    zenoh_message,
)
from workers.executor import Executor, JobIdentity, error_result, job_identity

log = logging.getLogger(__name__)

POLL_S = 0.25
"""How often the idle main loop looks at the stop event, the parent process and the link."""
CLOSE_LOST_S = 2.0
"""Seconds a lost session gets to close before the worker goes on without waiting for it."""
EXIT_OK, EXIT_ERROR = 0, 1


class _Abandon(BaseException):
    """Raised by the signal handler to abandon the job in progress, or the wait for one, at once
    (a ``BaseException``, so that refiners catching ``Exception`` do not swallow it)."""


def _read_jobs(jobs: zenoh.Subscriber, inbox: queue.Queue[tuple[JobIdentity, bytes] | None],
               holding: threading.Event,
               refuse: Callable[[JobIdentity], None]) -> None:
    """Reader thread: job payloads from the zenoh channel into ``inbox`` with their identity,
    until undeclared. A payload with no one to answer is dropped; a job that comes while one is
    held (``holding``: taken and not answered yet) is refused."""
    try:
        for sample in jobs:
            payload = sample.payload.to_bytes()
            identity = job_identity(payload)
            if identity is None or not identity.reply_to:
                log.warning("dropped a job payload without a readable id or coordinator")
                continue
            if holding.is_set():
                refuse(identity)
                continue
            holding.set()
            inbox.put((identity, payload))
    except Exception as exc:  # noqa: BLE001 - the channel closed with the session
        log.debug("job reader ends: %s", exc)
    inbox.put(None)


def _answer_info(queries: zenoh.Queryable, key: str, hello: bytes) -> None:
    """Reader thread: answer every info query with ``hello``, until undeclared."""
    try:
        for query in queries:
            with query:
                query.reply(key, hello)
    except Exception as exc:  # noqa: BLE001 - the channel closed with the session
        log.debug("info responder ends: %s", exc)


def worker_config(connect: Sequence[str], security: LinkSecurity = NO_SECURITY
                  ) -> zenoh.Config:
    """The worker's zenoh configuration; ``ValueError`` naming the endpoint zenoh refuses or
    the security option that cannot work."""
    if not connect:
        raise ValueError("a worker needs at least one endpoint to connect to")
    check_endpoints(connect)
    security.check(connect=connect)
    return session_config(connect=connect, mode="client", security=security)


OPEN_RETRY_S = (0.25, 4.0)
"""First and largest wait (seconds, doubling) between attempts to reach the coordinator."""


def _open_session(config: zenoh.Config, stop: threading.Event, parent_pid: int | None,
                  connect: Sequence[str]) -> zenoh.Session | None:
    """The worker's session, once an endpoint answers (a worker may start before its
    coordinator or router); ``None`` if told to stop first. Says once why it waits, and again
    when the reason changes: nobody listens yet, or someone listens and refuses this worker."""
    wait, said = OPEN_RETRY_S[0], None
    while not stop.is_set() and not _parent_gone(parent_pid):
        try:
            return zenoh.open(config)
        except zenoh.ZError as exc:
            refusing = [e for e in connect if _something_listens(e)]
            if refusing and said != "refused":
                log.error("%s refused this worker: wrong user or password (--user, "
                          "--password-file), or TLS that does not match (--tls-ca, tls/ or "
                          "tcp/); retrying", ", ".join(refusing))
                said = "refused"
            elif not refusing and said != "silent":
                log.warning("no answer at %s yet (%s); retrying", ", ".join(connect),
                            zenoh_message(exc))
                said = "silent"
        stop.wait(wait)
        wait = min(2 * wait, OPEN_RETRY_S[1])
    return None


def _something_listens(endpoint: str, timeout: float = 1.0) -> bool:
    """Whether a TCP connection to a ``tcp/`` or ``tls/`` endpoint's address is accepted."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.split("#")[0].rpartition(":")
    if proto not in ("tcp", "tls") or not port.isdigit():
        return False
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            return True
    except OSError:
        return False


def _parent_gone(parent_pid: int | None) -> bool:
    return parent_pid is not None and os.getppid() != parent_pid


def run_worker(
    connect: Sequence[str],
    *,
    namespace: str = DEFAULT_NAMESPACE,
    worker_id: str | None = None,
    stop: threading.Event | None = None,
    parent_pid: int | None = None,
    executor: Executor | None = None,
    security: LinkSecurity = NO_SECURITY,
) -> int:
    """Serve jobs until stopped (see the module docstring); return the exit code (0 stopped).

    ``connect``: zenoh endpoints of the coordinator or a router (``tcp/HOST:PORT``);
    ``worker_id``: default :func:`common.transport.new_worker_id`; ``stop``: set it to stop;
    ``parent_pid``: also stop when this process is no longer our parent (local launchers pass
    their pid, so that workers never outlive them); ``executor``: one already started (the
    command line starts it before zenoh is loaded), closed on return; ``security``: TLS files
    and credentials (:mod:`common.link_security`). SIGTERM/SIGINT handlers
    are installed only when called from the main thread (and restored on return).
    ``ValueError`` for a bad endpoint, namespace or worker id; exit code 1 when zenoh fails at
    run time or the executor does not start.
    """
    config = worker_config(connect, security)
    keys = Keys(namespace)
    worker_id = check_worker_id(worker_id) if worker_id is not None else new_worker_id()
    stop = stop if stop is not None else threading.Event()
    # Set while this thread waits for a job or a job's answer: a signal then ends the wait now.
    interruptible = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        log.info("worker %s: %s received, stopping", worker_id, signal.Signals(signum).name)
        stop.set()
        if interruptible.is_set():
            raise _Abandon

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGTERM, signal.SIGINT):
            previous[signum] = signal.signal(signum, on_signal)
    started_at = time.time()
    if executor is None:
        executor = Executor()
        executor.start()  # it imports the simulator while the session opens
    try:
        hello = None
        while True:
            session = _open_session(config, stop, parent_pid, connect)
            if session is None:
                return EXIT_OK
            lost = False
            try:
                if hello is None:
                    refiners = executor.ready()
                    hello = WorkerHello(worker_id, socket.gethostname(), os.getpid(), refiners,
                                        PROTOCOL_VERSION, started_at).to_msgpack()
                if stop.is_set():
                    return EXIT_OK
                lost = _serve(session, keys, worker_id, hello, executor, stop, interruptible,
                              parent_pid)
            finally:
                _close(session, worker_id, wait=None if not lost else CLOSE_LOST_S)
            if not lost or stop.is_set():
                break
            log.warning("worker %s: lost its link to %s; joining again with a new session",
                        worker_id, ", ".join(connect))
    except zenoh.ZError as exc:
        log.error("worker %s: zenoh: %s", worker_id, exc)
        return EXIT_ERROR
    except RuntimeError as exc:
        log.error("worker %s: %s", worker_id, exc)
        return EXIT_ERROR
    finally:
        executor.close()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    log.info("worker %s: stopped", worker_id)
    return EXIT_OK


def _close(session: zenoh.Session, worker_id: str, wait: float | None) -> None:
    """Close ``session``; with ``wait`` (a lost session, whose close may hang on a dead link),
    in a background thread given that many seconds."""
    if wait is None:
        session.close()
        return
    closer = threading.Thread(target=session.close, name="close-lost-session", daemon=True)
    closer.start()
    closer.join(wait)
    if closer.is_alive():
        log.info("worker %s: the lost session is still closing; going on without it", worker_id)


def _linked(session: zenoh.Session) -> bool:
    """Whether the session has a link to anyone (a router, or a coordinator as a peer)."""
    return bool(session.info.links())


def _serve(session: zenoh.Session, keys: Keys, worker_id: str, hello: bytes, executor: Executor,
           stop: threading.Event, interruptible: threading.Event, parent_pid: int | None) -> bool:
    """The worker's declarations and main loop, on an open session; ``True`` when it returns
    because the session lost its last link (see the module docstring), else ``False``."""
    inbox: queue.Queue[tuple[JobIdentity, bytes] | None] = queue.Queue()
    holding = threading.Event()

    def answer(identity: JobIdentity, result: RefinementResult) -> None:
        data = result.to_msgpack()
        if len(data) > MAX_ANSWER_BYTES:
            log.warning("job %s: the answer is %d bytes, over the limit", result.job_id, len(data))
            data = error_result(result.job_id, result.attempt,
                                f"the answer is {len(data)} bytes, over the limit of "
                                f"{MAX_ANSWER_BYTES}", result.time_s, result.scenes).to_msgpack()
        session.put(keys.result(identity.reply_to, worker_id), data,
                    congestion_control=zenoh.CongestionControl.BLOCK)

    def refuse(identity: JobIdentity) -> None:
        log.info("job %s of %s refused: this worker holds another job", identity.job_id,
                 identity.reply_to)
        answer(identity, RefinementResult(identity.job_id, identity.attempt, "busy", (),
                                          RefinementFailure(None, (), "the worker was busy")))

    jobs = session.declare_subscriber(keys.job(worker_id), zenoh.handlers.FifoChannel(64))
    info = session.declare_queryable(keys.info(worker_id), zenoh.handlers.FifoChannel(16))
    readers = [
        threading.Thread(target=_read_jobs, args=(jobs, inbox, holding, refuse), name="jobs",
                         daemon=True),
        threading.Thread(target=_answer_info, args=(info, keys.info(worker_id), hello),
                         name="info", daemon=True),
    ]
    for reader in readers:
        reader.start()
    token = session.liveliness().declare_token(keys.worker(worker_id))
    log.info("worker %s: serving %s", worker_id, keys.job(worker_id))
    lost = False
    held = None  # the busy token while a job runs
    try:
        while not stop.is_set():
            if _parent_gone(parent_pid):
                log.info("worker %s: parent process %d is gone, stopping", worker_id, parent_pid)
                break
            interruptible.set()
            try:
                taken = inbox.get(timeout=POLL_S)
            except queue.Empty:
                if not stop.is_set() and not _linked(session):
                    lost = True
                    break
                continue
            finally:
                interruptible.clear()
            if taken is None:  # the channel closed under us
                break
            identity, payload = taken
            # Other coordinators see this token and send this worker nothing meanwhile.
            held = session.liveliness().declare_token(keys.busy(worker_id, identity.reply_to))
            interruptible.set()
            try:
                result = executor.run(payload, identity.job_id, identity.attempt,
                                      identity.max_time)
            finally:
                interruptible.clear()
            # Free before answering: the coordinator may send the next job the moment it has
            # the answer, and that job must not meet a worker that still says it is busy.
            holding.clear()
            held.undeclare()
            held = None
            if result is not None:
                answer(identity, result)
    except _Abandon:
        log.info("worker %s: stopped %s", worker_id,
                 "waiting for a job" if held is None else "the job in progress")
    finally:
        if not lost:  # a lost session's declarations go with it
            token.undeclare()
            jobs.undeclare()
            info.undeclare()
            for reader in readers:
                reader.join(timeout=2.0)
    return lost


def check_options(connect: Sequence[str], namespace: str, worker_id: str | None,
                  security: LinkSecurity = NO_SECURITY) -> None:
    """``ValueError`` naming the first bad endpoint, namespace, worker id or security option."""
    worker_config(connect, security)
    Keys(namespace)
    if worker_id is not None:
        check_worker_id(worker_id)
