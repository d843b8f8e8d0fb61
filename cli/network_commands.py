"""The ``stamp worker`` and ``stamp router`` sub-commands: the processes other machines run.

``stamp worker --connect ENDPOINT`` is one refinement worker (:func:`workers.service.run_worker`)
joining a coordinator, or a router both reach; local launchers (``coordinator.local_workers``)
start the same command. ``stamp router --listen ENDPOINT`` forwards between coordinators and
workers that cannot reach each other directly. Both take the TLS and user/password options of
:func:`cli.arguments.add_security_arguments`. Both stop on SIGTERM or SIGINT with exit code 0;
a bad endpoint is exit code 2.
"""

from __future__ import annotations

import argparse
import logging
import sys

from cli.arguments import add_security_arguments, security_from
from common.transport import DEFAULT_NAMESPACE

EXIT_OK, EXIT_BAD_INPUT = 0, 2

log = logging.getLogger(__name__)


def add_network_commands(sub: argparse._SubParsersAction) -> None:
    """Register ``worker`` and ``router`` on the ``stamp`` parser."""
    worker = sub.add_parser("worker", help="run one worker that joins a coordinator",
                            description="Serve refinement jobs of any coordinator reachable "
                                        "through the endpoint.")
    worker.add_argument("--connect", action="append", required=True, metavar="ENDPOINT",
                        help="zenoh endpoint of the coordinator or a router, e.g. "
                             "tcp/10.0.0.5:7447 (repeat to give several)")
    worker.add_argument("--namespace", default=DEFAULT_NAMESPACE,
                        help=f"key-expression prefix shared with the coordinator "
                             f"(default {DEFAULT_NAMESPACE})")
    worker.add_argument("--worker-id", default=None,
                        help="this worker's id (default HOST-PID-RANDOM)")
    worker.add_argument("--parent-pid", type=int, default=None, metavar="PID",
                        help="exit when process PID is no longer this worker's parent "
                             "(used by local launchers)")
    add_security_arguments(worker, listens=False, connects=True)
    worker.set_defaults(run=_cmd_worker)

    router = sub.add_parser("router", help="run a zenoh router for coordinators and workers "
                                           "on machines that do not reach each other directly")
    router.add_argument("--listen", action="append", metavar="ENDPOINT", required=True,
                        help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)")
    add_security_arguments(router, listens=True, connects=False)
    router.set_defaults(run=_cmd_router)


def _cmd_worker(args: argparse.Namespace) -> int:
    from workers.executor import Executor

    # The executor child first, while this process has no thread and no zenoh: a fork is
    # safe, and it imports the simulator while this one opens its session.
    executor = Executor()
    executor.start(fork=True)
    from workers.service import check_options, run_worker

    security = security_from(args)
    try:
        check_options(args.connect, args.namespace, args.worker_id, security)
    except ValueError as exc:
        executor.close()
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return run_worker(args.connect, namespace=args.namespace, worker_id=args.worker_id,
                      parent_pid=args.parent_pid, executor=executor, security=security)


def _cmd_router(args: argparse.Namespace) -> int:
    """A zenoh router that coordinators and workers on other machines both connect to, until
    SIGTERM or SIGINT."""
    import signal
    import threading

    from common.link_security import LinkSecurityError
    from common.transport import EndpointError, open_session

    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    try:
        with open_session(args.listen, mode="router", security=security_from(args)):
            log.info("router listening on %s", ", ".join(args.listen))
            stop.wait()
    except (EndpointError, LinkSecurityError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return EXIT_OK
