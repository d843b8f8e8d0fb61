"""``stamp submit``, ``stamp watch`` and ``stamp fetch``: clients of a ``stamp serve``.

``--server`` (default ``$STAMP_SERVER``, else ``http://127.0.0.1:8000``) and ``--token``
(default ``$STAMP_TOKEN``) say where and as whom. ``submit`` prints the new problem's id;
``watch`` follows its events (Server-Sent Events, resumed with ``Last-Event-ID`` when the
connection drops) with a progress line on stderr and exits with the solve's exit code
(``cli.exit_codes``); ``fetch`` writes its policy file (the refined part so far while it runs).
Only the standard library: a client machine needs no more than ``stamp`` itself.

Exit codes besides a solve's: 2 the server refused the request (the detail is printed), 5 the
server cannot be reached or failed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

from cli.arguments import fraction, non_negative_int, positive_float
from cli.exit_codes import EXIT_BAD_INPUT, EXIT_OF_STATUS, EXIT_OK, EXIT_UNAVAILABLE
from cli.solve_command import ProgressLine, print_result

if TYPE_CHECKING:
    import urllib.error

DEFAULT_SERVER = "http://127.0.0.1:8000"
RECONNECTS = 20
"""How many times ``watch`` reconnects to a stream that dropped before its end."""


class ClientError(Exception):
    """A request that failed: the exit code and the message to print."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


class Client:
    """Requests to one server, with the bearer token when there is one."""

    def __init__(self, server: str, token: str | None, timeout: float = 30.0) -> None:
        self.server = server.rstrip("/")
        self.token = token
        self.timeout = timeout

    def _request(self, method: str, path: str, body: Any = None,
                 headers: dict[str, str] | None = None, timeout: float | None = None):
        import urllib.error  # here: every ``stamp`` process (workers too) imports this module
        import urllib.request

        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(self.server + path, data=data, method=method)
        if data is not None:
            request.add_header("Content-Type", "application/json")
        if self.token:
            request.add_header("Authorization", f"Bearer {self.token}")
        for key, value in (headers or {}).items():
            request.add_header(key, value)
        try:
            return urllib.request.urlopen(request, timeout=timeout or self.timeout)
        except urllib.error.HTTPError as exc:
            detail = _detail(exc)
            code = EXIT_BAD_INPUT if 400 <= exc.code < 500 else EXIT_UNAVAILABLE
            raise ClientError(code, f"{method} {path}: {exc.code} {detail}") from None
        except (urllib.error.URLError, OSError) as exc:
            reason = getattr(exc, "reason", exc)
            raise ClientError(EXIT_UNAVAILABLE, f"cannot reach {self.server}: {reason}") from None

    def json(self, method: str, path: str, body: Any = None) -> Any:
        with self._request(method, path, body) as answer:
            return json.loads(answer.read())

    def raw(self, path: str) -> bytes:
        with self._request("GET", path) as answer:
            return answer.read()

    def events(self, path: str, last_id: str | None) -> Iterator[tuple[str, str, dict]]:
        """``(id, kind, data)`` of a Server-Sent Events stream, until the server closes it."""
        headers = {"Accept": "text/event-stream"}
        if last_id:
            headers["Last-Event-ID"] = last_id
        with self._request("GET", path, headers=headers, timeout=60.0) as stream:
            fields: dict[str, str] = {}
            for raw in stream:
                line = raw.decode("utf-8").rstrip("\r\n")
                if not line:
                    if "data" in fields:
                        yield fields.get("id", ""), fields.get("event", "message"), json.loads(
                            fields["data"])
                    fields = {}
                elif not line.startswith(":"):
                    key, _, value = line.partition(":")
                    value = value[1:] if value.startswith(" ") else value
                    fields[key] = fields[key] + "\n" + value if key in fields else value


def _detail(exc: urllib.error.HTTPError) -> str:
    try:
        detail = json.loads(exc.read()).get("detail")
    except (ValueError, AttributeError):
        return exc.reason or ""
    if isinstance(detail, list):  # a validation error: name each field
        return "; ".join(f"{'.'.join(str(p) for p in d.get('loc', [])[1:])}: {d.get('msg')}"
                         for d in detail)
    return str(detail)


def _client(args: argparse.Namespace) -> Client:
    return Client(args.server or os.environ.get("STAMP_SERVER") or DEFAULT_SERVER,
                  args.token or os.environ.get("STAMP_TOKEN") or None)


def _run(command):
    def run(args: argparse.Namespace) -> int:
        try:
            return command(_client(args), args)
        except ClientError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return exc.code
    return run


# -- the commands ---------------------------------------------------------------------------------


def _params(client: Client, domain: str, pairs: list[str]) -> dict[str, Any]:
    """``--set KEY=VALUE`` as JSON values of the types the server's domain schema gives."""
    kinds = {}
    for d in client.json("GET", "/v1/domains"):
        if d["name"] == domain:
            kinds = {p["name"]: p["schema"]["type"] for p in d["parameters"]}
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise ClientError(EXIT_BAD_INPUT, f"--set {pair!r}: expected KEY=VALUE")
        out[key.strip()] = _typed(text.strip(), kinds.get(key.strip()))
    return out


def _typed(text: str, kind: str | None) -> Any:
    """``text`` as a JSON value of ``kind`` (``integer``, ``number``, ``boolean``, ``string``);
    left as text when it is not one (the server then names the parameter and the type)."""
    try:
        if kind == "integer":
            return int(text)
        if kind == "number":
            return float(text)
    except ValueError:
        return text
    if kind == "boolean" and text.lower() in ("true", "false", "1", "0", "yes", "no"):
        return text.lower() in ("true", "1", "yes")
    return text


def _submit(client: Client, args: argparse.Namespace) -> int:
    body: dict[str, Any] = {"domain": args.domain, "seed": args.seed, "order": args.order,
                            "cost": args.cost, "priority": args.priority,
                            "target_coverage": args.target_coverage,
                            "time_limit": args.time_limit}
    if args.problem:
        body["problem"] = args.problem
    if args.set:
        body["params"] = _params(client, args.domain, args.set)
    created = client.json("POST", "/v1/problems", body)
    print(json.dumps(created) if args.json else created["id"])
    return EXIT_OK


def _watch(client: Client, args: argparse.Namespace) -> int:
    progress = ProgressLine(quiet=args.quiet)
    last_id, final, tries, snap = None, None, 0, None
    while final is None:
        try:
            for event_id, kind, data in client.events(f"/v1/problems/{args.id}/events", last_id):
                last_id = event_id or last_id
                if kind == "snapshot":
                    snap = SimpleNamespace(**data)
                    progress.update(snap)
                elif kind == "done":
                    final = data
        except ClientError as exc:
            if exc.code != EXIT_UNAVAILABLE or tries >= RECONNECTS:
                raise
        if final is None:  # the stream dropped before its end: resume after the last event
            tries += 1
            if tries > RECONNECTS:
                raise ClientError(EXIT_UNAVAILABLE, f"the event stream of {args.id} kept "
                                                    "dropping")
            time.sleep(min(0.5 * tries, 5.0))
    if snap is not None:
        progress.update(snap, final=True)
    view = client.json("GET", f"/v1/problems/{args.id}")
    print_result(view, args.json, ("status", "coverage", "goal_probability", "refined_paths",
                                   "total_paths", "refined_actions", "time_s", "worker_time_s"))
    if view.get("error"):
        print(f"error: {view['error']}", file=sys.stderr)
    return EXIT_OF_STATUS.get(view["status"], EXIT_UNAVAILABLE)


def _fetch(client: Client, args: argparse.Namespace) -> int:
    from common.files import output_problem, write_atomically

    out = Path(args.out)
    if problem := output_problem(out):
        raise ClientError(EXIT_BAD_INPUT, f"--out {out}: {problem}")
    body = client.raw(f"/v1/problems/{args.id}/policy")
    try:
        write_atomically(out, body)
    except OSError as exc:
        raise ClientError(EXIT_BAD_INPUT, f"--out {out}: {exc.strerror or exc}") from None
    coverage = json.loads(body).get("stats", {}).get("coverage")
    print(f"{out}: policy of {args.id}, coverage {coverage}", file=sys.stderr)
    return EXIT_OK


def add_client_commands(sub: argparse._SubParsersAction) -> None:
    """Register ``submit``, ``watch`` and ``fetch`` on the ``stamp`` parser."""

    def server_options(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--server", metavar="URL",
                            help=f"the service (default $STAMP_SERVER, else {DEFAULT_SERVER})")
        parser.add_argument("--token", help="its bearer token (default $STAMP_TOKEN)")

    submit = sub.add_parser("submit", help="submit a problem to a stamp serve; prints its id")
    submit.add_argument("domain", help="a domain (GET /v1/domains)")
    submit.add_argument("--problem", help="a named problem of the domain (default: its first)")
    submit.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="set a problem parameter (repeatable)")
    submit.add_argument("--seed", type=non_negative_int, default=0)
    submit.add_argument("--time-limit", type=positive_float, default=300.0, metavar="S")
    submit.add_argument("--target-coverage", type=fraction, default=1.0, metavar="X")
    submit.add_argument("--order", choices=("pc", "random"), default="pc")
    submit.add_argument("--cost", choices=("sum", "product"), default="sum")
    submit.add_argument("--priority", type=positive_float, default=1.0,
                        help="weight in the fair share of workers (default 1)")
    submit.add_argument("--json", action="store_true", help="print the problem as JSON")
    server_options(submit)
    submit.set_defaults(run=_run(_submit))

    watch = sub.add_parser("watch", help="follow a problem's coverage until it ends; exits with "
                                         "its exit code")
    watch.add_argument("id", help="the problem's id")
    watch.add_argument("--json", action="store_true", help="print the final problem as JSON")
    watch.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    server_options(watch)
    watch.set_defaults(run=_run(_watch))

    fetch = sub.add_parser("fetch", help="download a problem's policy file (stamp-policy/2)")
    fetch.add_argument("id", help="the problem's id")
    fetch.add_argument("--out", required=True, metavar="FILE", help="where to write it")
    server_options(fetch)
    fetch.set_defaults(run=_run(_fetch))
