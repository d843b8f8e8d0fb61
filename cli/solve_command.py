"""The ``stamp solve`` and ``stamp domains`` sub-commands.

``stamp solve`` is the embedded default of the design: it opens the coordinator's zenoh session
on a free loopback endpoint, starts ``--workers`` local worker processes that join it (the same
``stamp worker`` code that joins from other machines), and runs the scheduler
(``coordinator.scheduler``) on the one problem while a progress line on stderr shows coverage,
paths and workers. ``--listen`` opens the session
on endpoints other machines can reach (``stamp worker --connect`` joins there); ``--connect``
joins an existing zenoh network as well (a router that workers connect to).

Exit codes (``cli.exit_codes``): 0 ``solved`` or ``partial`` (the target coverage was reached
first); 1 ``infeasible``; 2 bad input (unknown domain, problem or parameter); 3 ``timeout``;
4 ``failed`` (an error of the domain or the solver); 130 ``cancelled`` (Ctrl-C: the workers
stop, the summary so far is printed and ``--out`` written). A Ctrl-C after the solve has ended
keeps its result and status (:class:`KeptAfterTheEnd`).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import threading
from pathlib import Path

from cli.arguments import (
    add_security_arguments,
    fraction,
    non_negative_int,
    positive_float,
    security_from,
)
from cli.exit_codes import EXIT_BAD_INPUT, EXIT_OF_STATUS, EXIT_OK

log = logging.getLogger(__name__)


class ProgressLine:
    """The live progress line on stderr: rewritten in place on a terminal, one line per second
    (and at the end) otherwise, so logs stay readable."""

    def __init__(self, stream=sys.stderr, quiet: bool = False) -> None:
        self.stream = stream
        self.quiet = quiet
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self._last_print = -1.0
        self._last_text = ""

    @staticmethod
    def text(snap) -> str:
        return (f"coverage {snap.coverage:.3f} of {snap.goal_probability:.3f}  "
                f"paths {snap.refined_paths}/{snap.total_paths}  prg {snap.prg_nodes}  "
                f"jobs {snap.jobs_in_flight}  workers {snap.workers}  {snap.elapsed:6.1f} s")

    def update(self, snap, final: bool = False) -> None:
        if self.quiet:
            return
        text = self.text(snap)
        if self.tty:
            self.stream.write("\r\x1b[2K" + text + ("\n" if final else ""))
            self.stream.flush()
        elif final or (snap.elapsed - self._last_print >= 1.0 and text != self._last_text):
            print(text, file=self.stream, flush=True)
            self._last_print = snap.elapsed
        self._last_text = text


def _cmd_domains(args: argparse.Namespace) -> int:
    from domains.registry import installed_domains

    domains = installed_domains()
    if args.json:
        print(json.dumps([d.to_plain() for d in domains.values()]))
        return EXIT_OK
    for d in domains.values():
        print(f"{d.name}: {d.description}")
        for p in d.parameters:
            choices = f" (one of {', '.join(map(str, p.choices))})" if p.choices else ""
            print(f"  --set {p.name}=<{type(p.default).__name__}>  default {p.default!r}"
                  f"{choices}: {p.description}")
        for p in d.problems:
            params = " ".join(f"{k}={v}" for k, v in p.params.items())
            print(f"  --problem {p.name}  {params}  {p.description}")
    return EXIT_OK


def _cmd_solve(args: argparse.Namespace) -> int:
    from common.files import output_problem
    from common.problem import DomainError, parse_overrides
    from domains.registry import get_domain

    if args.out and (problem := output_problem(args.out)):
        print(f"error: --out {args.out}: {problem}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        domain = get_domain(args.domain)
        instance = domain.build(args.problem, parse_overrides(args.set or ()), args.seed)
    except DomainError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    from coordinator.embedded import run_solve
    from coordinator.solve_types import SolveOptions

    options = SolveOptions(seed=args.seed, time_limit=args.time_limit,
                           target_coverage=args.target_coverage, order=args.order,
                           cost=args.cost, abstraction=args.abstraction)
    from common.link_security import LinkSecurityError
    from common.transport import EndpointError, free_tcp_endpoint

    listen = list(args.listen or ())
    if not args.workers and not listen and not args.connect:
        # Nobody would come: say where workers can join (a free port on loopback).
        listen = [free_tcp_endpoint()]
        print(f"no local workers (--workers 0): start workers with 'stamp worker --connect "
              f"{listen[0]}'", file=sys.stderr, flush=True)
    with KeptAfterTheEnd() as keep:
        try:
            summary, solve = run_solve(instance, options, workers=args.workers,
                                       connect=args.connect or (), listen=listen,
                                       security=security_from(args),
                                       progress=ProgressLine(quiet=args.quiet),
                                       on_snapshot=keep.watch)
        except (EndpointError, LinkSecurityError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        return _report(args, summary, solve)


def _report(args: argparse.Namespace, summary: dict, solve) -> int:
    """Write ``--out`` and print the summary of an ended solve; the exit code."""
    if summary["error"]:
        print(f"error: {summary['error']}", file=sys.stderr)
    code = EXIT_OF_STATUS[summary["status"]]
    if args.out and solve.dag is not None:
        from common.policy_file import write_policy
        from coordinator.policy_export import policy_file

        try:
            write_policy(policy_file(solve), args.out)
            summary["policy_file"] = str(Path(args.out))
        except OSError as exc:  # checked before the solve; the disk may still fill up
            print(f"error: --out {args.out}: {exc.strerror or exc}", file=sys.stderr)
            code = EXIT_BAD_INPUT
    print_result(summary, args.json, ("status", "coverage", "goal_probability", "refined_paths",
                                      "total_paths", "prg_nodes", "refined_actions", "time_s"))
    return code


class KeptAfterTheEnd:
    """Ctrl-C once the solve has ended does not lose its result: the first one is noted and
    ignored while the workers stop, ``--out`` is written and the summary printed (with the
    solve's own status and exit code); a second one interrupts at once. Before the end, Ctrl-C
    cancels the solve as usual (``coordinator.embedded.run_solve``). Active in the main thread
    only, and not where SIGINT is ignored (a background job)."""

    def __init__(self) -> None:
        self.ended = False
        self._previous: object = None

    def watch(self, snap, _local=None) -> None:
        """``run_solve``'s ``on_snapshot``: the solve has ended once a snapshot says so."""
        from coordinator.solve_types import FINAL_STATUSES

        self.ended = self.ended or snap.status in FINAL_STATUSES

    def __enter__(self) -> KeptAfterTheEnd:
        if (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
            self._previous = signal.signal(signal.SIGINT, self._on_interrupt)
        return self

    def _on_interrupt(self, signum, frame) -> None:
        if not self.ended:
            raise KeyboardInterrupt
        signal.signal(signal.SIGINT, self._previous)  # the next one interrupts
        print("interrupt: the solve has ended; finishing its output (Ctrl-C again to stop now)",
              file=sys.stderr, flush=True)

    def __exit__(self, *exc: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


def print_result(result: dict, as_json: bool, keys: tuple[str, ...]) -> None:
    """A solve's result on stdout: one JSON object, or ``keys`` one per line."""
    if as_json:
        print(json.dumps(result))
        return
    for key in keys:
        print(f"{key:<17} {result[key]}")


def add_solve_commands(sub: argparse._SubParsersAction) -> None:
    """Register ``solve`` and ``domains`` on the ``stamp`` parser."""
    solve = sub.add_parser(
        "solve", help="compute a task and motion policy with local (and remote) workers",
        description="Refine the abstract policy of a domain's problem into motion plans, "
                    "most probable and cheapest paths first, until the target coverage.")
    solve.add_argument("domain", help="a domain (see stamp domains)")
    solve.add_argument("--problem", help="a named problem of the domain (default: its first)")
    solve.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="set a problem parameter (repeatable)")
    solve.add_argument("--seed", type=non_negative_int, default=0,
                       help="layout and search seed (default 0)")
    solve.add_argument("--workers", type=non_negative_int, default=os.cpu_count() or 1,
                       help="local worker processes (default: the number of cores)")
    solve.add_argument("--connect", action="append", metavar="ENDPOINT",
                       help="also join this zenoh endpoint (e.g. a router, tcp/10.0.0.5:7447), "
                            "repeatable")
    solve.add_argument("--listen", action="append", metavar="ENDPOINT",
                       help="listen here for workers of other machines (e.g. "
                            "tcp/0.0.0.0:7447; default: a free loopback port), repeatable")
    solve.add_argument("--time-limit", type=positive_float, default=300.0, metavar="S",
                       help="stop after S seconds (status timeout, exit code 3); default 300")
    solve.add_argument("--target-coverage", type=fraction, default=1.0, metavar="X",
                       help="stop once coverage reaches X (default 1.0)")
    solve.add_argument("--order", choices=("pc", "random"), default="pc",
                       help="refine paths by largest p/c (default) or at random (the baseline)")
    solve.add_argument("--cost", choices=("sum", "product"), default="sum",
                       help="c of p/c: the sum (default) or the product of the generator "
                            "domain sizes of a path's unrefined actions")
    solve.add_argument("--abstraction", choices=("eager", "lazy"), default="eager",
                       help="replan on new failure facts at once (default) or when no "
                            "refinement job is left")
    solve.add_argument("--out", metavar="FILE", help="write the policy file (stamp-policy/2)")
    solve.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    solve.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    add_security_arguments(solve, listens=True, connects=True)
    solve.set_defaults(run=_cmd_solve)

    domains = sub.add_parser("domains", help="list the domains, their parameters and problems")
    domains.add_argument("--json", action="store_true", help="print one JSON array")
    domains.set_defaults(run=_cmd_domains)
