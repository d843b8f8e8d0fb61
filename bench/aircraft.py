"""Aircraft inspection benchmark: solve times at the paper's three sensor-miss probabilities, and
p/c order against random on the same problem.

Every solve runs through :func:`coordinator.embedded.run_solve` (the code path of ``stamp
solve``; real zenoh, worker processes, PyBullet, OMPL), with ``--workers`` workers (default 2),
seeds ``1..runs``:

- **solve**: ``aircraft-6`` at q = 0.05, 0.1 and 0.15 with the p/c order: solved runs, median
  time (target: at most 60 s; the paper: 2,875 s), root-to-leaf paths of the policy tree and
  refined actions in the DAG;
- **order**: ``aircraft-6`` at q = 0.1, p/c and random interleaved per seed: t80 (the time
  coverage first reaches 80% of its final value), median per order, and the ratio (target: at
  most 0.3), with the coverage curves of both orders (median and the band between the fastest and
  slowest run) in ``bench/figures/aircraft_order.png``.

Output: the tables on stdout and in ``bench/results/aircraft.md``, every run in
``aircraft.json``.

Usage: ``python bench/aircraft.py [--runs 5] [--workers 2] [--sections solve,order]``
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from dataclasses import asdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from solve import COVERAGE_FRACTION, Run, fmt, median, solve_once  # noqa: E402

DOMAIN = "aircraft_inspection"
PROBLEM = "aircraft-6"
MISS = (0.05, 0.1, 0.15)
TARGET_SECONDS = 60.0
PAPER_SECONDS = 2875.0
ORDER_TARGET = 0.3


def section_solve(args) -> tuple[list[Run], str]:
    runs, lines = [], [
        "| problem | q | workers | runs | solved | median time_s | max time_s | paths | "
        "median refined actions | median goal probability | target | paper |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for q in MISS:
        rs = []
        for seed in range(1, args.runs + 1):
            run, solve = solve_once("solve", DOMAIN, PROBLEM, {"q": str(q)}, seed, args.workers,
                                    "pc", args.time_limit)
            paths = solve.snapshot().total_paths
            rs.append((run, paths))
        runs += [r for r, _ in rs]
        solved = [r for r, _ in rs if r.status == "solved"]
        lines.append(
            f"| {PROBLEM} | {q} | {args.workers} | {len(rs)} | {len(solved)} | "
            f"{fmt(median([r.time_s for r in solved]))} | "
            f"{fmt(max((r.time_s for r in solved), default=None))} | "
            f"{fmt(median([p for _, p in rs]), 0)} | "
            f"{fmt(median([r.refined_actions for r, _ in rs]), 0)} | "
            f"{fmt(median([r.goal_probability for r, _ in rs]), 3)} | <= {TARGET_SECONDS:g} s "
            f"| {PAPER_SECONDS:,.0f} s |")
    return runs, "\n".join(lines)


def section_order(args) -> tuple[list[Run], str]:
    runs = []
    for seed in range(1, args.runs + 1):
        for order in ("pc", "random"):
            runs.append(solve_once("order", DOMAIN, PROBLEM, {}, seed, args.workers, order,
                                   args.time_limit)[0])
    t80 = {o: median([r.time_to(COVERAGE_FRACTION) for r in runs if r.order == o])
           for o in ("pc", "random")}
    lines = [f"{args.workers} workers; t80: time until coverage first reaches "
             f"{COVERAGE_FRACTION:.0%} of its final value; first: the first covered path.", "",
             "| order | runs | solved | median first s | median t80 s | median t80 - first s "
             "| median time_s | t80 / time_s |", "|---|---|---|---|---|---|---|---|"]
    after = {}
    for order in ("pc", "random"):
        rs = [r for r in runs if r.order == order]
        total = median([r.time_s for r in rs])
        after[order] = median([r.time_to(COVERAGE_FRACTION) - r.first_coverage() for r in rs
                               if r.first_coverage() is not None])
        lines.append(f"| {order} | {len(rs)} | {sum(r.status == 'solved' for r in rs)} | "
                     f"{fmt(median([r.first_coverage() for r in rs]))} | {fmt(t80[order])} | "
                     f"{fmt(after[order])} | {fmt(total)} | "
                     f"{fmt(t80[order] / total if t80[order] and total else None)} |")
    ratio = t80["pc"] / t80["random"] if t80["pc"] and t80["random"] else None
    met = "met" if ratio is not None and ratio <= ORDER_TARGET else "NOT met"
    lines += ["", f"p/c t80 / random t80 = {fmt(ratio)} (target: at most {ORDER_TARGET}: {met})",
              f"counted from each run's first covered path: p/c / random = "
              f"{fmt(after['pc'] / after['random'] if after['pc'] and after['random'] else None)}",
              f"root solve alone (the abstract plan before any job, common to both orders): "
              f"{fmt(root_solve_seconds())} s"]
    return runs, "\n".join(lines)


def root_solve_seconds() -> float:
    """How long the first abstract solve of the problem takes, in this process."""
    import time

    from coordinator.abstract_model import AbstractModel
    from domains.registry import get_domain

    model = AbstractModel(get_domain(DOMAIN).build(PROBLEM))
    started = time.perf_counter()
    model.solve_growing(model.init)
    return time.perf_counter() - started


def plot(runs: list[Run], path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for order, colour in (("pc", "tab:blue"), ("random", "tab:red")):
        rs = [r for r in runs if r.order == order and r.timeline]
        if not rs:
            continue
        end = max(r.timeline[-1][0] for r in rs)
        grid = [end * i / 200 for i in range(201)]

        def at(run: Run, t: float) -> float:
            value = 0.0
            for s, c in run.timeline:
                if s > t:
                    break
                value = c
            return value

        curves = [[at(r, t) for t in grid] for r in rs]
        columns = list(zip(*curves))
        ax.fill_between(grid, [min(c) for c in columns], [max(c) for c in columns],
                        color=colour, alpha=0.2)
        ax.plot(grid, [median(list(c)) for c in columns], color=colour,
                label=f"{order} (median of {len(rs)})")
        t80 = median([r.time_to(COVERAGE_FRACTION) for r in rs])
        if t80:
            ax.axvline(t80, color=colour, linestyle=":", linewidth=1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("coverage (probability mass refined)")
    ax.set_title(f"{PROBLEM}, q = 0.1: p/c against random (dotted: t80)")
    ax.legend(loc="lower right")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return True


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--time-limit", type=float, default=300.0)
    parser.add_argument("--sections", default="solve,order")
    parser.add_argument("--out-dir", type=Path, default=ROOT / "bench" / "results")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    sections = [s for s in args.sections.split(",") if s]
    report, every = [f"# aircraft inspection ({args.runs} seeds, {args.workers} workers)"], []
    for name, fn in (("solve", section_solve), ("order", section_order)):
        if name in sections:
            runs, table = fn(args)
            every += runs
            report += ["", f"## {name}", "", table]
            if name == "order" and plot(runs, ROOT / "bench" / "figures" / "aircraft_order.png"):
                report += ["", "![p/c against random](../figures/aircraft_order.png)"]
    text = "\n".join(report) + "\n"
    print(text)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    (args.out_dir / "aircraft.md").write_text(text)
    (args.out_dir / "aircraft.json").write_text(json.dumps([asdict(r) for r in every], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
