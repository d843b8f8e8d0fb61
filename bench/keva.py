"""Keva benchmark: solve times and refined actions for the structures, beside the paper.

Every structure (and tower-12 cut to its first 6 planks) solved with ``stamp solve``'s code
path (:func:`bench.solve.solve_once`: the embedded coordinator, ``--workers`` local worker
processes, real PyBullet and OMPL), seeds ``1..runs``: how many were solved, the median and
largest ``time_s``, and the median refined actions against 4 n (the bound merging equal nodes
gives: the 2^(n-1) root-to-leaf paths cost about 4 refined actions a plank). Targets from the
issue (2 workers, median of 5 seeds), the paper's times (its timeout 4,000 s).

Usage: ``python bench/keva.py [--runs 5] [--workers 2]``; writes ``bench/results/keva.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.solve import fmt, median, solve_once  # noqa: E402

ROWS = (
    ("tower-6", "tower-12", {"planks": "6"}, 6, None, None),
    ("tower-12", "tower-12", {}, 12, 30.0, 2232.36),
    ("tower-24", "tower-24", {}, 24, 120.0, None),
    ("3pi", "3pi", {}, 9, 30.0, 1356.34),
    ("twisted-tower-12", "twisted-tower-12", {}, 12, 40.0, 3249.92),
    ("twisted-tower-24", "twisted-tower-24", {}, 24, None, None),
)
"""(row, named problem, overrides, planks, target median s, the paper's mean s)."""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--time-limit", type=float, default=300.0)
    parser.add_argument("--out-dir", type=Path, default=ROOT / "bench" / "results")
    args = parser.parse_args(argv)
    lines = ["| structure | planks | paths | runs | solved | median time_s | max time_s | "
             "median refined actions | 4 n | target | paper |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    data = []
    for row, problem, overrides, n, target, paper in ROWS:
        runs = [solve_once("keva", "keva", problem, overrides, seed, args.workers, "pc",
                           args.time_limit)[0] for seed in range(1, args.runs + 1)]
        data += [dict(r.__dict__, row=row) for r in runs]
        solved = [r for r in runs if r.status == "solved"]
        line = (f"| {row} | {n} | {2 ** (n - 1):,} | {len(runs)} | {len(solved)} | "
                f"{fmt(median([r.time_s for r in solved]))} | "
                f"{fmt(max((r.time_s for r in solved), default=None))} | "
                f"{fmt(median([r.refined_actions for r in runs]), 0)} | {4 * n} | "
                f"{'-' if target is None else f'<= {target:g} s'} | "
                f"{'-' if paper is None else f'{paper:,.0f} s'} |")
        lines.append(line)
        print(line, flush=True)
    table = "\n".join(lines)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    (args.out_dir / "keva.md").write_text(f"# Keva benchmark\n\n{table}\n")
    (args.out_dir / "keva.json").write_text(json.dumps(data, indent=1))
    print(f"\n{table}\nresults: {args.out_dir / 'keva.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
