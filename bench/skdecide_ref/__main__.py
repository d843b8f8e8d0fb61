"""Command line: solve one PPDDL problem with scikit-decide's LRTDP (see lrtdp_ref).

Why a separate process: the benchmark runs every solver in its own subprocess with a
time limit, so a hang or a crash of the C++ core cannot take the benchmark down.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile

from .lrtdp_ref import DEAD_END_COST, solve_ppddl


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, solve, print a summary (and a JSON last line with --json)."""
    ap = argparse.ArgumentParser(prog="python -m skdecide_ref", description=__doc__)
    ap.add_argument("domain")
    ap.add_argument("problem")
    ap.add_argument("--dead-end-cost", type=float, default=DEAD_END_COST)
    ap.add_argument("--epsilon", type=float, default=1e-4)
    ap.add_argument("--heuristic", choices=["zero", "deadend"], default="zero")
    ap.add_argument("--time-budget", type=float, default=None, help="LRTDP's own budget, s")
    ap.add_argument("--no-eval", action="store_true", help="skip policy evaluation")
    ap.add_argument("--no-fix-plado", action="store_true",
                    help="run plado 0.1.6 as shipped (wrong on conditional probabilistic effects)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="skd-ppddl-") as tmp:
        res = solve_ppddl(
            args.domain,
            args.problem,
            tmp,
            dead_end_cost=args.dead_end_cost,
            epsilon=args.epsilon,
            heuristic=args.heuristic,
            time_budget_s=args.time_budget,
            evaluate=not args.no_eval,
            fix_plado=not args.no_fix_plado,
        )
    # The C++ core logs to stdout too: keep our lines last and flushed.
    sys.stdout.flush()
    print(
        f"status={res.status} value={res.value:.6f} expected_cost={res.expected_cost:.6f} "
        f"goal_probability={res.goal_probability} states={res.states_expanded} "
        f"time_s={res.time_s:.3f}",
        flush=True,
    )
    if args.json:
        print(json.dumps(res.to_json()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
