"""The zenoh transport between the coordinator and its workers: sessions, key expressions, ids.

Topology. The coordinator opens a zenoh session that *listens* on one endpoint (e.g.
``tcp/127.0.0.1:7447``); every worker opens a session that *connects* to it (or to a zenoh
router both connect to, as the docker compose file does). All sessions are peers with multicast
scouting and gossip off: nothing is discovered, every link is an endpoint someone configured.
:func:`session_config` builds that configuration for both sides.

Key expressions, under a namespace (default ``stamp``; :class:`Keys`):

- ``stamp/jobs/<worker_id>``: the coordinator puts a :class:`~common.refinement.RefinementJob`
  (msgpack) for that worker; the worker subscribes;
- ``stamp/results/<coordinator_id>/<worker_id>``: the worker puts the
  :class:`~common.refinement.RefinementResult` of a job of that coordinator (the job says which:
  ``reply_to``); each coordinator subscribes to its own ``stamp/results/<coordinator_id>/*``, so
  any number of coordinators can share workers (and a router) without hearing each other;
- ``stamp/workers/<worker_id>``: the worker's liveliness token, alive as long as its session is
  (a killed worker's token goes at once, a hung one's after the lease, :data:`LEASE_MS`);
- ``stamp/busy/<worker_id>/<coordinator_id>``: a liveliness token the worker holds while it runs
  a job of that coordinator, so other coordinators do not send it one meanwhile (a job that
  comes anyway is answered ``busy``, not run: a worker holds one job at a time);
- ``stamp/info/<worker_id>``: a queryable answering with the worker's :class:`WorkerHello`.

A worker declares its job subscriber and its info queryable *before* its liveliness token, so a
coordinator that sees the token can send it a job at once.

Delivery semantics: a job is put once, reliably (``CongestionControl.BLOCK``); a worker that dies
holding it never answers, and the coordinator (``coordinator.worker_pool``) reports the job lost
and may send it again. A job may therefore run more than once; results are merged idempotently by
``(job_id, attempt)``.

Plain data and zenoh only: no PyBullet, no OMPL, nothing from ``workers``.
"""

from __future__ import annotations

import json
import logging
import os
import re
import secrets
import socket
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import msgpack

from common.link_security import NO_SECURITY, LinkSecurity
from common.refinement import PROTOCOL_VERSION, WireFormatError

if TYPE_CHECKING:
    import zenoh

DEFAULT_NAMESPACE = "stamp"

LEASE_MS = 3000
"""Zenoh link lease (``transport/link/tx/lease``), milliseconds: a peer that sends nothing for
this long (a hung or stopped process, a cut cable) is dropped, and its liveliness token with it.
zenoh's default is 10 s; 3 s detects a hung worker quickly and still leaves a busy one (whose
keep-alives come from zenoh's own threads, not from Python) a wide margin."""

KEEP_ALIVE = 4
"""Keep-alive messages per lease (``transport/link/tx/keep_alive``): one every 750 ms."""

MAX_ANSWER_BYTES = 16 * 1024 * 1024
"""Largest answer a worker sends and a coordinator reads (a refined job is some hundred kB): a
worker replaces a larger one by a ``worker error`` saying so."""

HELLO_VERSION = 1
"""Version of the :class:`WorkerHello` wire form; a reader refuses any other."""

_CHUNK = re.compile(r"[A-Za-z0-9_.\-]+")
_UNSAFE = re.compile(r"[^A-Za-z0-9_.\-]+")


def session_config(
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    *,
    lease_ms: int = LEASE_MS,
    mode: str = "peer",
    security: LinkSecurity = NO_SECURITY,
) -> zenoh.Config:
    """A peer-mode zenoh configuration that listens on ``listen`` and connects to ``connect``.

    ``mode="client"`` is what workers use: a client reaches the coordinator whether it connects
    to the coordinator's own endpoint or to a router both connect to (measured: two peers joined
    only through a router do not hear each other), and it reconnects by itself when the
    coordinator comes back after a restart; ``mode="router"`` forwards between the sessions
    connected to it, as a zenoh router process does.

    - no multicast scouting, no gossip: links are exactly the endpoints given (and a peer with no
      ``listen`` endpoints opens no port at all, where zenoh's default listens on every
      interface);
    - listening fails loudly: :func:`zenoh.open` raises ``zenoh.ZError`` when a ``listen``
      endpoint cannot be bound (e.g. the port is taken);
    - connecting does not: a worker started before its coordinator keeps retrying (zenoh's
      default back-off, 1 s doubling to 4 s) and joins when the coordinator comes up, or comes
      back after a restart;
    - lease ``lease_ms`` with :data:`KEEP_ALIVE` keep-alives per lease (see :data:`LEASE_MS`);
    - TLS files and credentials of ``security`` (:mod:`common.link_security`).
    """
    import zenoh  # here, so that what only names keys (the CLI's parser) never loads zenoh

    if lease_ms <= 0:
        raise ValueError("lease_ms must be positive")
    if mode not in ("peer", "client", "router"):
        raise ValueError(f"mode must be peer, client or router, not {mode!r}")
    config = zenoh.Config()
    settings: Mapping[str, object] = {
        "mode": mode,
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
        "listen/endpoints": list(listen),
        "listen/exit_on_failure": True,
        "connect/endpoints": list(connect),
        "connect/exit_on_failure": False,
        "transport/link/tx/lease": int(lease_ms),
        "transport/link/tx/keep_alive": KEEP_ALIVE,
        **security.settings(),
    }
    for key, value in settings.items():
        config.insert_json5(key, json.dumps(value))
    return config


class EndpointError(ValueError):
    """An endpoint that is not one, or cannot be listened on (the message names it)."""


_SOURCE = re.compile(r"\s+at /\S+?:\d+\.?")
_LISTENER = re.compile(r"^Can not create a new \w+ listener bound to \S+: ")
_OS_ERROR = re.compile(r"\[[^\[\]]*?: ([^\[\]]+ \(os error \d+\))\.?\]")


def zenoh_message(exc: BaseException) -> str:
    """A zenoh error's text without the Rust source locations and wrapping it carries."""
    text = _SOURCE.sub("", str(exc))
    text = _OS_ERROR.sub(r"\1", text)
    return _LISTENER.sub("", " ".join(text.split()))


def check_endpoints(*groups: Sequence[str]) -> None:
    """:class:`EndpointError` naming the first endpoint zenoh does not read as one."""
    for endpoints in groups:
        for endpoint in endpoints:
            try:
                session_config(connect=[endpoint])
            except Exception:  # zenoh.ZError: its configuration refused the text
                raise EndpointError(f"invalid endpoint {endpoint!r} (expected PROTOCOL/ADDRESS, "
                                    f"e.g. tcp/10.0.0.5:7447)") from None


def open_session(listen: Sequence[str] = (), connect: Sequence[str] = (), *,
                 mode: str = "peer", security: LinkSecurity = NO_SECURITY) -> zenoh.Session:
    """:func:`zenoh.open` on :func:`session_config`, with :class:`EndpointError` for an
    endpoint that is not one or cannot be bound (taken, not this machine's address) and
    :class:`~common.link_security.LinkSecurityError` for security options that cannot work."""
    import zenoh

    check_endpoints(listen, connect)
    security.check(listen, connect)
    try:
        return zenoh.open(session_config(listen=listen, connect=connect, mode=mode,
                                         security=security))
    except zenoh.ZError as exc:
        raise EndpointError(f"cannot listen on {', '.join(listen)}: {zenoh_message(exc)}"
                            ) from None


CONNECT_WARNING_S = 5.0
"""How long a session may have connected to nobody before :func:`warn_if_unanswered` says so."""


def warn_if_unanswered(session: zenoh.Session, connect: Sequence[str], log: logging.Logger,
                       after: float = CONNECT_WARNING_S) -> threading.Timer | None:
    """A daemon timer that logs a warning if, ``after`` seconds from now, ``session`` has
    reached no peer or router through ``connect`` (zenoh keeps retrying without a word);
    ``None`` when there is nothing to connect to."""
    if not connect:
        return None

    def check() -> None:
        try:
            reached = list(session.info.peers_zid()) + list(session.info.routers_zid())
        except Exception:  # noqa: BLE001 - the session closed meanwhile: nothing to say
            return
        if not reached:
            log.warning("nobody answers at %s after %g s (zenoh keeps trying)",
                        ", ".join(connect), after)

    timer = threading.Timer(after, check)
    timer.daemon = True
    timer.start()
    return timer


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """A TCP endpoint on ``host`` whose port was free a moment ago: ``tcp/127.0.0.1:PORT``.

    The port is found by binding port 0 and closing the socket again, so another process may take
    it before the caller listens on it; meant for tests and the embedded default on loopback.
    """
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        port = probe.getsockname()[1]
    return f"tcp/[{host}]:{port}" if family == socket.AF_INET6 else f"tcp/{host}:{port}"


def check_namespace(namespace: str) -> str:
    """``namespace`` if it is usable as a key-expression prefix (one or more ``/``-separated
    chunks of letters, digits, ``_``, ``.``, ``-``), else ``ValueError``."""
    if not all(_CHUNK.fullmatch(chunk) for chunk in namespace.split("/")):
        raise ValueError(
            f"namespace {namespace!r} must be '/'-separated chunks of letters, digits, '_', '.', "
            "'-'"
        )
    return namespace


def check_worker_id(worker_id: str) -> str:
    """``worker_id`` if it is one key-expression chunk (letters, digits, ``_``, ``.``, ``-``),
    else ``ValueError``."""
    if not _CHUNK.fullmatch(worker_id):
        raise ValueError(f"worker id {worker_id!r} must be letters, digits, '_', '.', '-'")
    return worker_id


def new_worker_id(host: str | None = None, pid: int | None = None) -> str:
    """A fresh worker id ``<host>-<pid>-<6 hex digits>`` (e.g. ``lab3-81234-9f2c1a``).

    The host name is this machine's (characters a key expression cannot hold become ``_``), the
    pid this process's; the random suffix keeps ids unique across pid reuse and restarts.
    """
    host = _UNSAFE.sub("_", host if host is not None else socket.gethostname()) or "host"
    return f"{host}-{os.getpid() if pid is None else pid}-{secrets.token_hex(3)}"


def split_worker_id(worker_id: str) -> tuple[str, int, str] | None:
    """``(host, pid, suffix)`` of an id made by :func:`new_worker_id`, or ``None`` for an id of
    another form (a worker may be given any id)."""
    parts = worker_id.rsplit("-", 2)
    if len(parts) != 3 or not parts[1].isdigit():
        return None
    return parts[0], int(parts[1]), parts[2]


@dataclass(frozen=True)
class Keys:
    """The key expressions of one namespace (see the module docstring)."""

    namespace: str = DEFAULT_NAMESPACE

    def __post_init__(self) -> None:
        check_namespace(self.namespace)

    def job(self, worker_id: str) -> str:
        """Where coordinators put jobs for ``worker_id``."""
        return f"{self.namespace}/jobs/{worker_id}"

    def result(self, coordinator_id: str, worker_id: str) -> str:
        """Where ``worker_id`` puts its answers to the jobs of ``coordinator_id``."""
        return f"{self.namespace}/results/{coordinator_id}/{worker_id}"

    def results_for(self, coordinator_id: str) -> str:
        """Every worker's answers to the jobs of ``coordinator_id``."""
        return f"{self.namespace}/results/{coordinator_id}/*"

    def worker(self, worker_id: str) -> str:
        """The liveliness token of ``worker_id``."""
        return f"{self.namespace}/workers/{worker_id}"

    def busy(self, worker_id: str, coordinator_id: str) -> str:
        """The liveliness token ``worker_id`` holds while it runs a job of ``coordinator_id``."""
        return f"{self.namespace}/busy/{worker_id}/{coordinator_id}"

    def info(self, worker_id: str) -> str:
        """The queryable answering with the :class:`WorkerHello` of ``worker_id``."""
        return f"{self.namespace}/info/{worker_id}"

    @property
    def all_workers(self) -> str:
        return f"{self.namespace}/workers/*"

    @property
    def all_busy(self) -> str:
        return f"{self.namespace}/busy/*/*"

    def worker_id_in(self, key_expr: object, kind: str) -> str | None:
        """The worker id in a key expression of ``kind`` (``jobs``, ``workers``, ``info``) of
        this namespace, or ``None`` if ``key_expr`` is not one."""
        parts = self._chunks(key_expr, kind, 1)
        return None if parts is None else parts[0]

    def pair_in(self, key_expr: object, kind: str) -> tuple[str, str] | None:
        """The two ids in a key expression of ``kind`` (``results``: coordinator and worker;
        ``busy``: worker and coordinator), or ``None`` if ``key_expr`` is not one."""
        parts = self._chunks(key_expr, kind, 2)
        return None if parts is None else (parts[0], parts[1])

    def _chunks(self, key_expr: object, kind: str, count: int) -> list[str] | None:
        prefix = f"{self.namespace}/{kind}/"
        key = str(key_expr)
        if not key.startswith(prefix):
            return None
        parts = key[len(prefix):].split("/")
        if len(parts) != count or not all(_CHUNK.fullmatch(p) for p in parts):
            return None
        return parts


@dataclass(frozen=True)
class WorkerHello:
    """What a worker says about itself when asked (its info queryable).

    ``refiners`` are the refiner libraries (job ``domain`` names) it can load; ``protocol`` is the
    :data:`~common.refinement.PROTOCOL_VERSION` of the jobs it reads; ``started_at`` is its start
    time (seconds since the epoch).
    """

    worker_id: str
    host: str
    pid: int
    refiners: tuple[str, ...] = ()
    protocol: int = PROTOCOL_VERSION
    started_at: float = 0.0

    def to_msgpack(self) -> bytes:
        return msgpack.packb(
            {
                "v": HELLO_VERSION,
                "kind": "worker-hello",
                "worker_id": self.worker_id,
                "host": self.host,
                "pid": self.pid,
                "refiners": list(self.refiners),
                "protocol": self.protocol,
                "started_at": self.started_at,
            },
            use_bin_type=True,
        )

    @classmethod
    def from_msgpack(cls, payload: bytes) -> WorkerHello:
        """Read a hello; ``WireFormatError`` if it is malformed or of another version."""
        try:
            data = msgpack.unpackb(payload, raw=False)
        except (msgpack.UnpackException, ValueError) as exc:
            raise WireFormatError(f"not a msgpack payload: {exc}") from exc
        if not isinstance(data, Mapping) or data.get("kind") != "worker-hello":
            raise WireFormatError("not a worker hello")
        if data.get("v") != HELLO_VERSION:
            raise WireFormatError(
                f"unsupported worker-hello version {data.get('v')!r} (this side speaks "
                f"{HELLO_VERSION})"
            )
        try:
            return cls(
                worker_id=str(data["worker_id"]),
                host=str(data["host"]),
                pid=int(data["pid"]),
                refiners=tuple(str(r) for r in data["refiners"]),
                protocol=int(data["protocol"]),
                started_at=float(data["started_at"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise WireFormatError(f"malformed worker hello: {exc!r}") from exc
