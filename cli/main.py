"""The ``stamp`` command line.

Each sub-command is a small function taking parsed arguments and returning an exit code:
0 success, 2 bad input (with a message naming file, line and column where there is one),
3 a time limit reached.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from collections.abc import Sequence

from cli.arguments import non_negative_int, positive_float
from cli.exit_codes import EXIT_CANCELLED
from cli.client_commands import add_client_commands
from cli.execute_command import add_execute_command
from cli.network_commands import add_network_commands
from cli.policy_commands import add_policy_commands
from cli.serve_command import add_serve_command
from cli.solve_command import add_solve_commands

EXIT_OK, EXIT_BAD_INPUT, EXIT_TIMEOUT = 0, 2, 3


def _cmd_ssp(args: argparse.Namespace) -> int:
    """Solve a PPDDL problem at the abstract level alone and print what the policy achieves."""
    from common.grounding import GroundingError, ground
    from common.ppddl import PPDDLError, load
    from coordinator.ssp import SolverTimeout, solve

    started = time.perf_counter()
    if args.example:
        from domains.examples import DELICATE_CANS

        args.files = [str(DELICATE_CANS)]
    elif not args.files:
        print("error: give DOMAIN.pddl PROBLEM.pddl (or one file holding both), or --example", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        parsed = load(args.files)
        task = ground(parsed)
    except (PPDDLError, GroundingError) as exc:
        print(exc, file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        result = solve(task, horizon=args.horizon, heuristic=args.heuristic, max_time=args.time_limit)
    except SolverTimeout as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_TIMEOUT
    report = {
        "domain": parsed.domain.name,
        "problem": parsed.problem.name,
        "horizon": args.horizon,
        "goal_probability": result.goal_probability,
        # JSON has no infinity: a cost that overflows a float is said as "inf".
        "expected_cost": result.expected_cost if math.isfinite(result.expected_cost) else "inf",
        "states_expanded": result.states_expanded,
        "passes": result.passes,
        "policy_size": result.policy_size,
        "atoms": len(task.atoms),
        "actions": len(task.actions),
        "time_s": round(time.perf_counter() - started, 6),
        "solve_time_s": round(result.time_s, 6),
    }
    if args.json:
        print(json.dumps(report))
    else:
        width = max(len(k) for k in report)
        for key, value in report.items():
            print(f"{key:<{width}}  {value}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="stamp", description="Stochastic task and motion planning.")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log to stderr: -v progress and lifecycle, -vv debug")
    sub = parser.add_subparsers(dest="command", required=True)

    ssp = sub.add_parser("ssp", help="solve a PPDDL problem at the abstract level (the SSP solver alone)",
                         description="Maximise the probability of reaching the goal, then minimise the "
                                     "expected cost; print what the optimal policy achieves.")
    ssp.add_argument("files", nargs="*", metavar="FILE",
                     help="DOMAIN.pddl PROBLEM.pddl, or one file holding both")
    ssp.add_argument("--example", action="store_true",
                     help="solve the bundled example (a pick among delicate, obstructing cans)")
    ssp.add_argument("--horizon", type=non_negative_int, default=None,
                     help="at most H actions (a finite-horizon, non-stationary policy); default unbounded")
    ssp.add_argument("--heuristic", choices=("hmax", "zero"), default="hmax", help=argparse.SUPPRESS)
    ssp.add_argument("--time-limit", type=positive_float, default=float("inf"), metavar="S",
                     help="give up after S seconds (exit code 3)")
    ssp.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    ssp.set_defaults(run=_cmd_ssp)
    add_solve_commands(sub)
    add_serve_command(sub)
    add_client_commands(sub)
    add_execute_command(sub)
    add_network_commands(sub)
    add_policy_commands(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    level = (logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)]
    logging.basicConfig(level=level, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return args.run(args)
    except KeyboardInterrupt:  # a second Ctrl-C while a command winds down
        print("interrupted", file=sys.stderr)
        return EXIT_CANCELLED


if __name__ == "__main__":
    sys.exit(main())
