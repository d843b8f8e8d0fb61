"""``stamp serve``: the long-lived service (HTTP API, dashboard, one scheduler for every problem,
local and remote workers, problems kept in SQLite).

HTTP binds to 127.0.0.1 by default; binding any other address needs a token (``--token`` or
``STAMP_TOKEN``), which every route but ``/healthz`` then requires. The zenoh endpoint workers
join is loopback too unless ``--listen`` says otherwise. The first line on stderr says where
both are; SIGINT or SIGTERM stops the service (problems still running are queued again at the
next start). Exit codes: 0 stopped, 2 bad input (an address that cannot be bound, a database
that cannot be opened, a public address without a token).
"""

from __future__ import annotations

import argparse
import ipaddress
import logging
import os
import socket
import sys
from pathlib import Path

from cli.arguments import add_security_arguments, non_negative_int, security_from
from cli.exit_codes import EXIT_BAD_INPUT, EXIT_OK

DEFAULT_HTTP = "127.0.0.1:8000"
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"

log = logging.getLogger(__name__)


def http_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:8000`` for IPv6) as a pair; ``ArgumentTypeError`` otherwise."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT (e.g. 127.0.0.1:8000), got {text!r}")
    return host, int(port)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def add_serve_command(sub: argparse._SubParsersAction) -> None:
    serve = sub.add_parser(
        "serve", help="run the service: HTTP API, dashboard, one worker pool for every problem",
        description="Solve problems submitted over HTTP on one shared pool of workers; "
                    "problems are kept in SQLite and survive restarts.")
    serve.add_argument("--http", type=http_address, default=http_address(DEFAULT_HTTP),
                       metavar="HOST:PORT",
                       help=f"where the HTTP API listens (default {DEFAULT_HTTP}; port 0: any "
                            "free port); another host than loopback needs a token")
    serve.add_argument("--listen", action="append", metavar="ENDPOINT",
                       help=f"zenoh endpoint workers join (default {DEFAULT_LISTEN}), "
                            "repeatable")
    serve.add_argument("--connect", action="append", metavar="ENDPOINT",
                       help="also join this zenoh endpoint (a router), repeatable")
    serve.add_argument("--workers", type=non_negative_int, default=os.cpu_count() or 1,
                       help="local worker processes (default: the number of cores)")
    serve.add_argument("--db", type=Path, default=Path("stamp.db"),
                       help="the SQLite file that keeps problems (default ./stamp.db)")
    serve.add_argument("--token", default=None,
                       help="bearer token every route but /healthz requires (default: "
                            "$STAMP_TOKEN, else none)")
    serve.add_argument("--max-active", type=non_negative_int, default=8, metavar="N",
                       help="problems solved at once, the others wait in line (default 8; "
                            "0: no limit)")
    serve.add_argument("--log-dir", type=Path, default=None,
                       help="where local workers write their logs (default: nowhere)")
    add_security_arguments(serve, listens=True, connects=True)
    serve.set_defaults(run=_cmd_serve)


def _cmd_serve(args: argparse.Namespace) -> int:
    host, port = args.http
    token = args.token or os.environ.get("STAMP_TOKEN") or None
    if not is_loopback(host) and token is None:
        print(f"error: --http {host}:{port} is not a loopback address: give --token or set "
              "STAMP_TOKEN", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        sock = _bind(host, port)
    except OSError as exc:
        print(f"error: cannot listen on {host}:{port} for HTTP: {exc.strerror or exc}",
              file=sys.stderr)
        return EXIT_BAD_INPUT

    import uvicorn

    from common.link_security import LinkSecurityError
    from common.transport import EndpointError
    from coordinator.api.app import create_app
    from coordinator.service.runtime import Service, ServiceConfig
    from coordinator.store import StoreError

    listen = tuple(args.listen or (DEFAULT_LISTEN,))
    service = Service(ServiceConfig(db=args.db, listen=listen, connect=tuple(args.connect or ()),
                                    workers=args.workers, max_active=args.max_active or None,
                                    log_dir=args.log_dir, security=security_from(args)))
    try:
        service.start()
    except (EndpointError, LinkSecurityError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        sock.close()
        return EXIT_BAD_INPUT
    except StoreError as exc:
        print(f"error: cannot open the database {exc}", file=sys.stderr)
        sock.close()
        return EXIT_BAD_INPUT
    bound_host, bound_port = sock.getsockname()[:2]
    shown = f"[{bound_host}]" if ":" in bound_host else bound_host
    print(f"stamp serve: http://{shown}:{bound_port}  workers join {', '.join(listen)}  "
          f"database {args.db}", file=sys.stderr, flush=True)
    app = create_app(service, token)
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", access_log=False,
                                           timeout_graceful_shutdown=3))
    try:
        server.run(sockets=[sock])
    finally:
        service.stop()
    return EXIT_OK


def _bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    sock.set_inheritable(True)
    return sock
