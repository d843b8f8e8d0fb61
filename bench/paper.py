"""The paper's results, reproduced: its table, its anytime figure, and a determinization baseline.

One command writes ``docs/results.md`` (and ``docs/images/paper-anytime.png``), generated, not
typed: every number in it comes from this run, with the commit, the machine and the date.

- **The table** (Shah and Srivastava, "Summary of times taken to solve the STAMP problems",
  timeout 4,000 s): every row solved over ``--seeds`` seeds (default 10; the paper used 50) with
  ``--workers`` workers (default 2) through ``stamp solve``'s code path
  (:func:`bench.solve.solve_once`): % solved within the paper's timeout, mean ± std and median
  of the time, the paper's figures beside them, and the ratio of our median to its mean.
- **The variations** (the paper's): the crush probability 0.1, 0.5, 0.9 for Cluttered-15 and the
  sensor's miss probability 0.05, 0.1, 0.15 for aircraft inspection.
- **The anytime figure**: one panel per domain and variation, coverage against time for the
  p/c order and for random order, the median over the seeds and its 25-75% band, the time to
  80% of the final coverage (t80) marked; the table beside it gives t80 / total time (the paper:
  "80% of probable executions are covered within about 30% of the total computation time").
- **The determinization baseline** (:mod:`bench.determinize`): a replanner that plans for each
  action's most likely outcome and replans when execution leaves its plan (FF-Replan), its exact
  goal probability and expected cost on each domain's abstract model, from the root state the
  solve ended with (the failure facts refinement learned included), beside the SSP policy's.

``--quick`` (3 seeds, the small problems only; the other rows say they were not run) checks in
CI's time that the document is generated; the full run is for people.

Usage: ``python bench/paper.py [--seeds 10] [--workers 2] [--quick] [--out docs/results.md]``.
"""

from __future__ import annotations

import argparse
import logging
import os
import platform
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.determinize import replanner_values  # noqa: E402
from bench.solve import Run, solve_once  # noqa: E402
from coordinator.ssp.lao import LAOStar  # noqa: E402
from domains.registry import installed_domains  # noqa: E402

PAPER_TIMEOUT = 4000.0
T80_FRACTION = 0.8


@dataclass(frozen=True)
class Row:
    """A row of the paper's table: its label and figures, and the problem that is it here."""

    label: str
    domain: str
    problem: str
    solved_pct: float
    mean_s: float
    std_s: float
    overrides: dict = field(default_factory=dict)
    quick: bool = False


ROWS = (
    Row("Cluttered-15", "cluttered_table", "cluttered-15", 100, 1120.21, 1014.54),
    Row("Cluttered-20", "cluttered_table", "cluttered-20", 83, 1244.32, 990.65),
    Row("Cluttered-25", "cluttered_table", "cluttered-25", 75, 1684.54, 890.78),
    Row("Aircraft Inspection", "aircraft_inspection", "aircraft-6", 100, 2875.01, 103.65),
    Row("3π", "keva", "3pi", 100, 1356.34, 75.8),
    Row("Tower-12", "keva", "tower-12", 100, 2232.36, 104.84),
    Row("Twisted-Tower-12", "keva", "twisted-tower-12", 80, 3249.92, 773.69),
    Row("Setting up a dining table", "dining_table", "dining-table", 100, 1287.23, 321.32,
        quick=True),
    Row("Find the can", "find_the_can", "find-the-can", 100, 36.74, 0.13, quick=True),
)
"""The paper's table, in its order."""


@dataclass(frozen=True)
class Panel:
    """A panel of the anytime figure: a problem (and variation) solved in both orders."""

    label: str
    domain: str
    problem: str
    overrides: dict = field(default_factory=dict)
    quick: bool = False
    """In the ``--quick`` figure."""
    full: bool = True
    """In the full figure (the quick run's small stand-ins are not)."""


PANELS = (
    Panel("Cluttered-15, crush 0.1", "cluttered_table", "cluttered-15-p0.1"),
    Panel("Cluttered-15, crush 0.5", "cluttered_table", "cluttered-15"),
    Panel("Cluttered-15, crush 0.9", "cluttered_table", "cluttered-15-p0.9"),
    Panel("Aircraft, miss 0.05", "aircraft_inspection", "aircraft-6-q0.05"),
    Panel("Aircraft, miss 0.1", "aircraft_inspection", "aircraft-6"),
    Panel("Aircraft, miss 0.15", "aircraft_inspection", "aircraft-6-q0.15"),
    Panel("Aircraft-4, miss 0.1", "aircraft_inspection", "aircraft-4", quick=True, full=False),
    Panel("3π", "keva", "3pi"),
    Panel("Tower-12", "keva", "tower-12"),
    Panel("Tower-4", "keva", "tower-4", quick=True, full=False),
    Panel("Twisted-Tower-12", "keva", "twisted-tower-12"),
    Panel("Dining table", "dining_table", "dining-table", quick=True),
    Panel("Find the can", "find_the_can", "find-the-can", quick=True),
)
"""The figure's panels: every domain, and the paper's variations."""

BASELINE = (("cluttered_table", "cluttered-15"), ("aircraft_inspection", "aircraft-6"),
            ("keva", "tower-12"), ("dining_table", "dining-table"),
            ("find_the_can", "find-the-can"))
QUICK_BASELINE = (("aircraft_inspection", "aircraft-4"), ("keva", "tower-4"),
                  ("dining_table", "dining-table"), ("find_the_can", "find-the-can"))


class Runs:
    """Solves done once and shared by the table, the figure and the baseline."""

    def __init__(self, args) -> None:
        self.args = args
        self.done: dict[tuple, list] = {}

    def get(self, domain: str, problem: str, order: str) -> list[tuple[Run, object]]:
        key = (domain, problem, order)
        if key not in self.done:
            self.done[key] = [
                solve_once("paper", domain, problem, {}, seed, self.args.workers, order,
                           self.args.time_limit)
                for seed in range(1, self.args.seeds + 1)]
        return self.done[key]


def _mean_std(values: list[float]) -> str:
    if not values:
        return "-"
    std = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{statistics.fmean(values):,.2f} ± {std:,.2f}"


def table(runs: Runs, quick: bool) -> list[str]:
    known = set(installed_domains())
    lines = ["| problem | % solved | mean time (s) | median (s) | the paper: % solved | the "
             "paper: mean time (s) | our median / its mean |", "|---|---|---|---|---|---|---|"]
    for row in ROWS:
        paper = f"{row.solved_pct:g} | {row.mean_s:,.2f} ± {row.std_s:,.2f}"
        if row.domain not in known:
            lines.append(f"| {row.label} | domain `{row.domain}` does not exist yet | - | - | "
                         f"{paper} | - |")
            continue
        if quick and not row.quick:
            lines.append(f"| {row.label} | not run (--quick) | - | - | {paper} | - |")
            continue
        rs = [r for r, _ in runs.get(row.domain, row.problem, "pc")]
        solved = [r for r in rs if r.status == "solved" and r.time_s <= PAPER_TIMEOUT]
        times = [r.time_s for r in solved]
        median = statistics.median(times) if times else None
        ratio = "-" if median is None else f"{median / row.mean_s:.2%}"
        lines.append(f"| {row.label} | {100 * len(solved) / len(rs):.0f} | {_mean_std(times)} | "
                     f"{'-' if median is None else f'{median:.2f}'} | {paper} | {ratio} |")
    return lines


def t80(run: Run) -> float | None:
    """When coverage first reached 80% of its final value."""
    return run.time_to(T80_FRACTION)


def _grid_coverage(rs: list[Run], grid: list[float]) -> list[list[float]]:
    out = []
    for r in rs:
        points, k, current = r.timeline, 0, 0.0
        row = []
        for t in grid:
            while k < len(points) and points[k][0] <= t:
                current = points[k][1]
                k += 1
            row.append(current)
        out.append(row)
    return out


def figure(runs: Runs, panels: list[Panel], path: Path) -> list[str]:
    """Draw the anytime figure; the t80 table's lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cols = 3
    rows = (len(panels) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
    lines = ["| panel | order | median t80 (s) | median total (s) | median t80 / total |",
             "|---|---|---|---|---|"]
    for ax, panel in zip(axes.flat, panels):
        for order, color in (("pc", "tab:blue"), ("random", "tab:orange")):
            rs = [r for r, _ in runs.get(panel.domain, panel.problem, order)]
            end = max(r.time_s for r in rs)
            grid = list(np.linspace(0.0, end, 200))
            cov = np.array(_grid_coverage(rs, grid))
            lo, mid, hi = (np.percentile(cov, q, axis=0) for q in (25, 50, 75))
            ax.fill_between(grid, lo, hi, color=color, alpha=0.25, linewidth=0)
            ax.plot(grid, mid, color=color, label="p/c" if order == "pc" else "random")
            t80s = [t for t in map(t80, rs) if t is not None]
            shares = [t80(r) / r.time_s for r in rs if t80(r) is not None and r.time_s > 0]
            if t80s:
                ax.axvline(statistics.median(t80s), color=color, linestyle=":", linewidth=1)
            lines.append(f"| {panel.label} | {'p/c' if order == 'pc' else 'random'} | "
                         f"{statistics.median(t80s) if t80s else float('nan'):.2f} | "
                         f"{statistics.median(r.time_s for r in rs):.2f} | "
                         f"{statistics.median(shares) if shares else float('nan'):.0%} |")
        ax.set_title(panel.label, fontsize=9)
        ax.set_xlabel("time (s)", fontsize=8)
        ax.set_ylabel("coverage", fontsize=8)
        ax.set_ylim(0, 1.02)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7, loc="lower right")
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return lines


def baseline(runs: Runs, problems) -> list[str]:
    lines = ["| domain | problem | most-likely replanner: goal probability | its expected cost "
             "| stamp's SSP policy: goal probability | its expected cost |",
             "|---|---|---|---|---|---|"]
    for domain, problem in problems:
        _, solve = runs.get(domain, problem, "pc")[0]
        task = solve.model.task
        root = solve.dag.root.abstract if solve.dag is not None else task.init
        goal, cost, _ = replanner_values(task, root)
        result = LAOStar(task).solve(root, max_time=runs.args.time_limit)
        lines.append(f"| {domain} | {problem} | {goal:.4f} | {cost:.3f} | "
                     f"{result.goal_probability:.4f} | {result.expected_cost:.3f} |")
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--time-limit", type=float, default=600.0)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results.md")
    parser.add_argument("-v", "--verbose", action="store_true")
    args = parser.parse_args(argv)
    args.seeds = args.seeds or (3 if args.quick else 10)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s: %(message)s")
    started = time.perf_counter()
    runs = Runs(args)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip() or "unknown"
    panels = [p for p in PANELS if (p.quick if args.quick else p.full)]
    figure_path = args.out.parent / "images" / "paper-anytime.png"
    rows = table(runs, args.quick)
    t80_lines = figure(runs, panels, figure_path)
    base = baseline(runs, QUICK_BASELINE if args.quick else BASELINE)
    command = "python bench/paper.py " + " ".join(argv if argv is not None else sys.argv[1:])
    doc = [
        "# The paper's results, reproduced",
        "",
        f"Generated by `{command.strip()}` at commit {commit} on {platform.node() or 'a host'}"
        f" ({os.cpu_count()} cores, Python {platform.python_version()}, "
        f"{platform.machine()}), {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
        f"{args.seeds} seeds per cell, {args.workers} workers, in "
        f"{time.perf_counter() - started:,.0f} s. The paper's figures are from Shah and "
        "Srivastava (timeout 4,000 s, 50 runs).",
        "",
        "## The table",
        "",
        *rows,
        "",
        "## Anytime coverage: p/c against random order",
        "",
        f"![coverage against time]({figure_path.relative_to(args.out.parent).as_posix()})",
        "",
        "Median over the seeds (line) and 25-75% band; the dotted line is the median time to "
        "80% of the final coverage (t80). The paper: \"in most cases, 80% of probable "
        "executions are covered within about 30% of the total computation time\".",
        "",
        *t80_lines,
        "",
        "## The determinization baseline",
        "",
        "A replanner that plans for each action's most likely outcome and replans when "
        "execution leaves its plan (FF-Replan's determinization), evaluated exactly on the "
        "abstract model from the root state the solve ended with (the facts refinement "
        "learned included), beside the SSP policy stamp refines.",
        "",
        *base,
        "",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(doc))
    print("\n".join(doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
