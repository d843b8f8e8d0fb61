"""Dining-table benchmark: solve times with real workers, and the goal probability of our
policy beside the most-likely determinization replanner's (``bench/determinize.py``).

Each named problem solved with ``stamp solve``'s code path (:func:`bench.solve.solve_once`:
``--workers`` local worker processes, real PyBullet and OMPL), seeds ``1..runs``: solved runs,
the median and largest ``time_s``, refined actions; target (the issue) median <= 15 s on 2
workers, the paper's 1,287 s.

Usage: ``python bench/dining_table.py [--runs 5] [--workers 2]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.determinize import replanner_goal_probability  # noqa: E402
from bench.solve import fmt, median, solve_once  # noqa: E402
from coordinator.abstract_model import AbstractModel  # noqa: E402
from domains.registry import get_domain  # noqa: E402

PROBLEMS = ("dining-table", "dining-table-steady")
TARGET_S, PAPER_S = 15.0, 1287.23


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--time-limit", type=float, default=120.0)
    args = parser.parse_args(argv)
    lines = ["| problem | runs | solved | median time_s | max time_s | refined actions | goal "
             "probability | most-likely replanner | target | paper |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for problem in PROBLEMS:
        runs = [solve_once("dining", "dining_table", problem, {}, seed, args.workers, "pc",
                           args.time_limit)[0] for seed in range(1, args.runs + 1)]
        solved = [r for r in runs if r.status == "solved"]
        task = AbstractModel(get_domain("dining_table").build(problem)).task
        baseline, _ = replanner_goal_probability(task, task.init)
        lines.append(
            f"| {problem} | {len(runs)} | {len(solved)} | "
            f"{fmt(median([r.time_s for r in solved]))} | "
            f"{fmt(max((r.time_s for r in solved), default=None))} | "
            f"{fmt(median([r.refined_actions for r in runs]), 0)} | "
            f"{fmt(median([r.goal_probability for r in runs]), 4)} | {baseline:.4f} | "
            f"<= {TARGET_S:g} s | {PAPER_S:,.0f} s |")
        print(lines[-1], flush=True)
    print("\n" + "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
