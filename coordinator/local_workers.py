"""Worker processes on this machine, for the embedded default (``stamp solve``) and tests.

:class:`LocalWorkers` starts ``count`` processes ``python -m cli worker --connect ENDPOINT`` (``stamp
worker``)
(each opens its own zenoh session: a fresh interpreter, never a fork of a process holding one),
and stops them again. Their stdout and stderr go to one log file per worker in ``log_dir``
(``worker-<index>.log``), or to ``/dev/null``: PyBullet, OMPL and zenoh never write to the user's
terminal. The workers run in a process session of their own, so a Ctrl-C in the terminal
reaches the coordinator only, which then stops them (:meth:`LocalWorkers.close`). Each worker is
told the launcher's pid and exits by itself when the launcher is gone, so a coordinator killed
without cleaning up leaves no workers behind.

Nothing here imports PyBullet or OMPL; the workers do, in their own processes.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Self

from common.transport import DEFAULT_NAMESPACE, Keys, split_worker_id

log = logging.getLogger(__name__)

_ROOT = Path(__file__).resolve().parent.parent
"""The directory holding the ``cli`` and ``workers`` packages (on the workers' ``PYTHONPATH``)."""


class LocalWorkers:
    """``count`` worker processes joining the coordinator listening on ``endpoint``.

    Started on construction; use as a context manager or call :meth:`close`. ``verbose`` passes
    ``-v`` to the workers (their INFO log lines land in the log files); ``worker_arguments`` are
    more ``stamp worker`` options (TLS and credentials:
    :meth:`common.link_security.LinkSecurity.worker_arguments`).
    """

    def __init__(
        self,
        endpoint: str,
        count: int,
        *,
        namespace: str = DEFAULT_NAMESPACE,
        log_dir: Path | None = None,
        verbose: bool = False,
        worker_arguments: Sequence[str] = (),
    ) -> None:
        if count < 0:
            raise ValueError("count must be 0 or more")
        Keys(namespace)  # a bad namespace fails here, not in every worker
        self.endpoint = endpoint
        self.namespace = namespace
        self.log_paths: list[Path | None] = []
        self._logs: list[IO[bytes]] = []
        self._processes: list[subprocess.Popen] = []
        self._closed = False
        command = [sys.executable, "-m", "cli", *(["-v"] if verbose else []), "worker",
                   "--connect", endpoint, "--namespace", namespace,
                   "--parent-pid", str(os.getpid()), *worker_arguments]
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(_ROOT), env.get("PYTHONPATH")) if p)
        # One worker is one core's worth of work: no BLAS thread pools competing with the
        # other workers (the user's own setting wins).
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(var, "1")
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)
        try:
            for index in range(count):
                output: IO[bytes] | int = subprocess.DEVNULL
                path = None
                if log_dir is not None:
                    path = log_dir / f"worker-{index}.log"
                    output = path.open("ab")
                    self._logs.append(output)
                self.log_paths.append(path)
                self._processes.append(subprocess.Popen(
                    command, stdin=subprocess.DEVNULL, stdout=output, stderr=subprocess.STDOUT,
                    env=env, start_new_session=True,
                ))
        except BaseException:
            self.close()
            raise
        log.info("started %d local workers for %s (pids %s)", count, endpoint, self.pids)

    @property
    def pids(self) -> list[int]:
        """Process ids, by worker index."""
        return [p.pid for p in self._processes]

    def __len__(self) -> int:
        return len(self._processes)

    def alive(self) -> list[bool]:
        """Whether each worker process is still running, by index."""
        return [p.poll() is None for p in self._processes]

    def returncodes(self) -> list[int | None]:
        """Exit codes by index (``None`` while running; ``-9`` after :meth:`kill`)."""
        return [p.poll() for p in self._processes]

    def index_of(self, worker_id: str) -> int | None:
        """The index of the worker whose id (of the default ``HOST-PID-RANDOM`` form) names one
        of these processes, or ``None``."""
        parts = split_worker_id(worker_id)
        if parts is None or parts[1] not in self.pids:
            return None
        return self.pids.index(parts[1])

    def kill(self, index: int) -> None:
        """SIGKILL worker ``index`` (fault injection) and reap it."""
        process = self._processes[index]
        if process.poll() is None:
            process.kill()
        process.wait()

    def close(self, timeout: float = 5.0) -> None:
        """Stop every worker: SIGTERM, up to ``timeout`` seconds for all of them to exit (each
        abandons its job in progress and closes its session), then SIGKILL (idempotent)."""
        if self._closed:
            return
        self._closed = True
        running = [p for p in self._processes if p.poll() is None]
        for process in running:
            with contextlib.suppress(ProcessLookupError):  # it exited meanwhile
                process.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout
        for process in running:
            try:
                process.wait(timeout=max(deadline - time.monotonic(), 0.0))
            except subprocess.TimeoutExpired:
                log.warning("worker pid %d did not stop within %g s: killing it", process.pid,
                            timeout)
                process.kill()
                process.wait()
        for output in self._logs:
            output.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

