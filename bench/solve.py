"""End-to-end benchmark of ``stamp solve``: solve times, p/c against random order, worker scaling.

Everything runs through :func:`coordinator.embedded.run_solve`, the code path of
``stamp solve``: the coordinator's zenoh session on a free loopback port, local worker processes
joining it, real PyBullet and OMPL. Sections (``--sections``, default all):

- **solve**: cluttered-15 and find-the-can, seeds ``1..runs``, ``--workers`` workers (default 2):
  time until ``status`` is ``solved`` (coverage = goal probability); median over the runs, beside
  the paper's times (1,120 s and 36.7 s). ``time_s`` is the solve's own clock (from the moment
  the coordinator has its session and the workers are starting); ``wall_s`` adds process
  start-up.
- **order**: each problem (``--order-problems``, default clear-delicate-6 and clear-delicate-8:
  six or eight delicate cans cleared off the table, 64 or 256 RTL paths of probability
  0.9^a 0.1^b) solved with ``--order pc`` under both cost models (``pc/sum``, the default, and
  ``pc/product``) and with ``--order random``, interleaved per seed; t80, the time at which
  coverage first reaches 80% of its final value, median per order, and its ratio to random's
  (target: at most 0.3), also counted from each run's first covered path. Both orders must
  first refine one whole path from the root (12 or 16 actions, serial): on clear-delicate-6 that
  alone is about a third of random's t80, so no order can meet the target there; on
  clear-delicate-8 the tree is four times wider for a first path a third longer. On the
  pick-a-target problems the tree has two to four paths and the serial discovery of
  obstructions dominates, so the order hardly matters there.
- **keva**: Keva towers of n = 6, 12 and 24 planks (2^(n-1) paths): time and refined actions,
  which merging equal nodes keeps at about 4 n (``bench/keva.py`` has every structure);
- **scaling**: refinement throughput (refined actions per second) with 1 and with 2 workers on
  the same batch of jobs (RTL paths of a solved policy, refined again from the root with fresh
  seeds), submitted through the coordinator's worker pool so that workers never wait for work;
  1- and 2-worker runs alternate; median ratio (target: at least 1.8). The solve times with 1
  and 2 workers on the same problem are reported as well.

Output: the tables on stdout, ``bench/results/solve.md``, ``solve.json`` (every run) and
``solve.png`` (coverage over time for every order, with matplotlib).

Usage: ``python bench/solve.py [--runs 5] [--workers 2] [--sections solve,order,scaling,keva]``
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common.problem import ProblemInstance
from common.refinement import Budget, PathStep, RefinementJob
from coordinator.events import JobDone, JobLost
from coordinator.solve_state import SolveState
from coordinator.solve_types import SolveOptions
from coordinator.embedded import run_solve
from domains.registry import get_domain

log = logging.getLogger("bench.solve")

PAPER_SECONDS = {"cluttered-15": 1120.0, "find-the-can": 36.7}
TARGET_SECONDS = {"cluttered-15": 20.0, "find-the-can": 2.0}
ORDER_TARGET = 0.3
SCALING_TARGET = 1.8
COVERAGE_FRACTION = 0.8


def order_label(order: str, cost: str) -> str:
    """An order as the tables name it: ``pc/sum``, ``pc/product`` or ``random``."""
    return order if order == "random" else f"{order}/{cost}"


@dataclass(frozen=True)
class Run:
    """One solve: what it was and what it reported."""

    section: str
    domain: str
    problem: str
    seed: int
    workers: int
    order: str
    status: str
    time_s: float
    wall_s: float
    coverage: float
    goal_probability: float
    refined_actions: int
    jobs: int
    replans: int
    timeline: list
    cost: str = "sum"
    largest_frontier: int = 0

    @property
    def label(self) -> str:
        return order_label(self.order, self.cost)

    def first_coverage(self) -> float | None:
        """When the first path was covered."""
        return next((t for t, c in self.timeline if c > 0), None)

    def time_to(self, fraction: float) -> float | None:
        """When coverage first reached ``fraction`` of its final value."""
        final = self.coverage
        if final <= 0:
            return None
        for t, c in self.timeline:
            if c >= fraction * final - 1e-12:
                return t
        return None


def solve_once(section: str, domain: str, problem: str, overrides: dict, seed: int, workers: int,
               order: str, time_limit: float, cost: str = "sum") -> tuple[Run, SolveState]:
    instance = get_domain(domain).build(problem, overrides, seed)
    started = time.perf_counter()
    summary, solve = run_solve(instance, SolveOptions(seed=seed, time_limit=time_limit,
                                                      order=order, cost=cost), workers=workers)
    frontier = solve.largest_frontier()
    run = Run(section, domain, problem, seed, workers, order, summary["status"],
              summary["time_s"], time.perf_counter() - started, summary["coverage"],
              summary["goal_probability"], summary["refined_actions"],
              summary["jobs"]["submitted"], summary["replans"], summary["timeline"], cost,
              frontier)
    log.info("%s %s seed %d %s x%d: %s in %.2f s (coverage %.3f)", section, problem, seed,
             run.label, workers, run.status, run.time_s, run.coverage)
    return run, solve


def median(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def fmt(value, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


# -- sections -------------------------------------------------------------------------------------


def section_solve(args) -> tuple[list[Run], str]:
    runs = []
    for domain, problem in (("cluttered_table", "cluttered-15"), ("find_the_can", "find-the-can")):
        for seed in range(1, args.runs + 1):
            runs.append(solve_once("solve", domain, problem, {}, seed, args.workers, "pc",
                                   args.time_limit)[0])
    lines = ["| problem | workers | runs | solved | median time_s | max time_s | median wall_s "
             "| target | paper |", "|---|---|---|---|---|---|---|---|---|"]
    for problem in ("cluttered-15", "find-the-can"):
        rs = [r for r in runs if r.problem == problem]
        solved = [r for r in rs if r.status == "solved"]
        lines.append(
            f"| {problem} | {args.workers} | {len(rs)} | {len(solved)} | "
            f"{fmt(median([r.time_s for r in solved]))} | "
            f"{fmt(max((r.time_s for r in solved), default=None))} | "
            f"{fmt(median([r.wall_s for r in solved]))} | < {TARGET_SECONDS[problem]:g} s | "
            f"{PAPER_SECONDS[problem]:g} s |")
    return runs, "\n".join(lines)


ORDERS = (("pc", "sum"), ("pc", "product"), ("random", "sum"))
"""The orders compared: p/c under each cost model of ``common.path_cost``, and random."""


def section_order(args) -> tuple[list[Run], str]:
    overrides = dict(kv.split("=", 1) for kv in args.order_set)
    runs, lines = [], []
    for problem in args.order_problems.split(","):
        rs = []
        for seed in range(1, args.runs + 1):
            for order, cost in ORDERS:  # interleaved, so that load drifts hit every order
                rs.append(solve_once("order", "cluttered_table", problem, overrides, seed,
                                     args.workers, order, args.time_limit, cost)[0])
        runs += rs
        lines += order_table(problem, rs, args) + [""]
    return runs, "\n".join(lines).rstrip()


def order_table(problem: str, runs: list[Run], args) -> list[str]:
    """One problem's order comparison: t80 per order and its ratio to random's."""
    labels = [order_label(o, c) for o, c in ORDERS]
    lines = [f"### {problem} {' '.join(args.order_set)}", "",
             f"{args.workers} workers; t80: time until coverage first reaches "
             f"{COVERAGE_FRACTION:.0%} of its final value.", "",
             "| order | runs | solved | median first coverage s | median t80 s | median time_s "
             "| median refined actions | t80 / random t80 | largest frontier |",
             "|---|---|---|---|---|---|---|---|---|"]
    t80 = {label: median([r.time_to(COVERAGE_FRACTION) for r in runs if r.label == label])
           for label in labels}
    for label in labels:
        rs = [r for r in runs if r.label == label]
        ratio = t80[label] / t80["random"] if t80[label] and t80["random"] else None
        lines.append(f"| {label} | {len(rs)} | {sum(r.status == 'solved' for r in rs)} | "
                     f"{fmt(median([r.first_coverage() for r in rs]))} | {fmt(t80[label])} | "
                     f"{fmt(median([r.time_s for r in rs]))} | "
                     f"{fmt(median([r.refined_actions for r in rs]), 0)} | {fmt(ratio)} | "
                     f"{max((r.largest_frontier for r in rs), default=0)} |")
    pc = [r for r in runs if r.label == "pc/sum" and r.coverage > 0]
    rnd = [r for r in runs if r.label == "random" and r.coverage > 0]
    after_first = {
        name: median([r.time_to(COVERAGE_FRACTION) - r.first_coverage() for r in rs])
        for name, rs in (("pc", pc), ("random", rnd))}
    ratio = t80["pc/sum"] / t80["random"] if t80["pc/sum"] and t80["random"] else None
    met = "met" if ratio is not None and ratio <= ORDER_TARGET else "NOT met"
    lines += ["", f"pc/sum t80 / random t80 = {fmt(ratio)} (target: at most {ORDER_TARGET}: "
                  f"{met})",
              f"counted from each run's first covered path (both orders must refine one whole "
              f"path first): pc/sum / random = "
              f"{fmt(after_first['pc'] / after_first['random'] if after_first['random'] else None)}"]
    return lines


def path_jobs(solve: SolveState, count: int) -> list[RefinementJob]:
    """``count`` jobs from the root, cycling through the goal-ending RTL paths of a solved
    policy, each with its own seed."""
    paths = []

    def walk(node, steps):
        if node.edge is None:
            if node.kind == "goal" and steps:
                paths.append(tuple(steps))
            return
        action = node.edge.concretization.action
        for outcome, child in node.edge.children:
            step = PathStep(action, outcome.name, solve.instance.outcomes(action))
            walk(child, steps + [step])

    walk(solve.dag.root, [])
    inst = solve.instance
    return [RefinementJob(job_id=f"bench/{i}", problem_key=inst.key, domain=inst.refiners,
                          scene=inst.scene, start=inst.start, steps=paths[i % len(paths)],
                          seed=i, budget=Budget(8, 20.0, 1.0), params=dict(inst.refiner_params))
            for i in range(count)]


def throughput(instance: ProblemInstance, jobs: list[RefinementJob], workers: int) -> dict:
    """Refine ``jobs`` on ``workers`` local workers through the worker pool, keeping every worker
    busy; refined actions per second of wall time (from the first submit, workers warmed up)."""
    import zenoh

    from common.transport import free_tcp_endpoint, session_config
    from coordinator.local_workers import LocalWorkers
    from coordinator.worker_pool import WorkerPool

    endpoint = free_tcp_endpoint()
    with zenoh.open(session_config(listen=[endpoint])) as session, \
            WorkerPool(session) as pool, LocalWorkers(endpoint, workers):
        deadline = time.perf_counter() + 30
        while len(pool.workers()) < workers and time.perf_counter() < deadline:
            pool.events(0.1)
        # Warm up: every worker builds the world once, outside the measurement.
        warm = [j for j in jobs[:workers]]
        pending = {pool.submit(j) for j in warm}
        while pending and time.perf_counter() < deadline:
            for ev in pool.events(0.1):
                if isinstance(ev, JobDone | JobLost):
                    pending.discard(ev.worker_id)
        queue = list(jobs)
        done = actions = 0
        started = time.perf_counter()
        in_flight = 0
        while queue or in_flight:
            while queue and pool.idle_workers():
                if pool.submit(queue[0]) is None:
                    break
                queue.pop(0)
                in_flight += 1
            for ev in pool.events(0.05):
                if isinstance(ev, JobDone):
                    in_flight -= 1
                    done += 1
                    actions += len(ev.result.concretizations) if ev.result.refined else 0
                elif isinstance(ev, JobLost):
                    in_flight -= 1
        elapsed = time.perf_counter() - started
    return {"workers": workers, "jobs": done, "refined_actions": actions, "seconds": elapsed,
            "actions_per_s": actions / elapsed}


def section_scaling(args) -> tuple[list[dict], str]:
    overrides = dict(kv.split("=", 1) for kv in args.order_set)
    base, solve = solve_once("scaling", "cluttered_table", args.scaling_problem, overrides, 1,
                             args.workers, "pc", args.time_limit)
    jobs = path_jobs(solve, args.scaling_jobs)
    rows = []
    for rep in range(args.runs):
        for workers in (1, 2):
            row = throughput(solve.instance, jobs, workers)
            row["rep"] = rep
            rows.append(row)
            log.info("throughput x%d: %.2f actions/s", workers, row["actions_per_s"])
    solves = []
    for seed in range(1, args.runs + 1):
        for workers in (1, 2):
            solves.append(solve_once("scaling", "cluttered_table", args.scaling_problem, overrides,
                                     seed, workers, "pc", args.time_limit)[0])
    m = {w: median([r["actions_per_s"] for r in rows if r["workers"] == w]) for w in (1, 2)}
    ratios = [b["actions_per_s"] / a["actions_per_s"]
              for a, b in zip(rows[0::2], rows[1::2])]
    t = {w: median([r.time_s for r in solves if r.workers == w]) for w in (1, 2)}
    lines = [f"Batch: {len(jobs)} jobs (RTL paths of {args.scaling_problem} seed 1 from the "
             f"root), {sum(len(j.steps) for j in jobs)} actions.", "",
             "| workers | median refined actions/s | median solve time_s |", "|---|---|---|",
             f"| 1 | {fmt(m[1])} | {fmt(t[1])} |", f"| 2 | {fmt(m[2])} | {fmt(t[2])} |", "",
             f"throughput 2 workers / 1 worker: median of paired ratios {fmt(median(ratios))} "
             f"(ratio of medians {fmt(m[2] / m[1] if m[1] else None)}; target at least "
             f"{SCALING_TARGET})",
             f"solve time 1 worker / 2 workers: {fmt(t[1] / t[2] if t[2] else None)}"]
    return rows + [r.__dict__ for r in solves] + [base.__dict__], "\n".join(lines)


KEVA_SIZES = (("tower-12", {"planks": "6"}, 6), ("tower-12", {}, 12), ("tower-24", {}, 24))
"""The Keva towers of the keva section: n = 6, 12 and 24 planks (``bench/keva.py`` has all)."""


def section_keva(args) -> tuple[list[Run], str]:
    runs = []
    lines = ["| planks | paths | runs | solved | median time_s | median refined actions | 4 n |",
             "|---|---|---|---|---|---|---|"]
    for problem, overrides, n in KEVA_SIZES:
        rs = [solve_once("keva", "keva", problem, overrides, seed, args.workers, "pc",
                         args.time_limit)[0] for seed in range(1, args.runs + 1)]
        runs += rs
        solved = [r for r in rs if r.status == "solved"]
        lines.append(f"| {n} | {2 ** (n - 1):,} | {len(rs)} | {len(solved)} | "
                     f"{fmt(median([r.time_s for r in solved]))} | "
                     f"{fmt(median([r.refined_actions for r in rs]), 0)} | {4 * n} |")
    return runs, "\n".join(lines)


COLORS = {"pc/sum": "tab:blue", "pc/product": "tab:green", "random": "tab:orange"}


def plot(order_runs: list[Run], path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no figure", file=sys.stderr)
        return False
    fig, ax = plt.subplots(figsize=(7, 4))
    for run in order_runs:
        ts = [t for t, _ in run.timeline]
        cs = [c for _, c in run.timeline]
        ax.step(ts, cs, where="post", color=COLORS[run.label], alpha=0.7,
                label=f"{run.problem} {run.label}")
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    ax.legend(unique.values(), unique.keys())
    ax.set_xlabel("seconds")
    ax.set_ylabel("coverage")
    ax.set_title("coverage over time, p/c vs random order")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return True


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--time-limit", type=float, default=120.0)
    parser.add_argument("--sections", default="solve,order,scaling,keva")
    parser.add_argument("--order-problems", default="clear-delicate-6,clear-delicate-8",
                        help="comma-separated problems of the order section")
    parser.add_argument("--scaling-problem", default="clear-delicate-6")
    parser.add_argument("--order-set", nargs="*", default=[])
    parser.add_argument("--scaling-jobs", type=int, default=24)
    parser.add_argument("--out-dir", type=Path, default=ROOT / "bench" / "results")
    parser.add_argument("-v", "--verbose", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s: %(message)s")
    sections = args.sections.split(",")
    args.out_dir.mkdir(parents=True, exist_ok=True)
    report, data = [], {}
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    meta = {"commit": commit, "python": platform.python_version(), "cpus": os.cpu_count(),
            "runs": args.runs, "workers": args.workers, "date": time.strftime("%Y-%m-%d %H:%M")}
    report.append(f"# stamp solve benchmark\n\ncommit {commit}, {meta['cpus']} cores, "
                  f"{meta['date']}, {args.runs} runs per cell, medians.\n")
    order_runs: list[Run] = []
    for name, fn in (("solve", section_solve), ("order", section_order),
                     ("scaling", section_scaling), ("keva", section_keva)):
        if name not in sections:
            continue
        rows, table = fn(args)
        if name == "order":
            order_runs = rows
        data[name] = [r.__dict__ if isinstance(r, Run) else r for r in rows]
        report.append(f"## {name}\n\n{table}\n")
        print(f"\n## {name}\n\n{table}", flush=True)
    (args.out_dir / "solve.md").write_text("\n".join(report))
    (args.out_dir / "solve.json").write_text(json.dumps({"meta": meta, **data}, indent=1))
    if order_runs and plot(order_runs, args.out_dir / "solve.png"):
        print(f"figure: {args.out_dir / 'solve.png'}")
    print(f"results: {args.out_dir / 'solve.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
