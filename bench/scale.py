"""How far one coordinator scales: synthetic workers over real zenoh, and real ones.

The coordinator is ``coordinator.embedded.run_solve`` (the code of ``stamp solve``: scheduler,
worker pool, merging) in this process, pinned to one core; the workers are
``bench/synthetic_workers.py`` processes on the other cores, each holding many workers that
answer every job after a fixed delay with a valid refinement (no geometry). The problem is a
chain of ``n`` fair coin flips in a fixed order (``2**n`` RTL paths, one action applicable per
state, so the abstract solve is cheap and the work is refining and merging). Sections
(``--sections``, default all):

- **capacity**: ``--capacity-workers`` (default 50) workers answering at once: answers merged
  per second over the steady part of the solve (from 10% to 90% of the jobs done), and the
  coordinator's CPU use meanwhile (target: at least 2,000 merged answers/s on one core);
- **utilisation**: 50, 100 and 200 workers at ``--delay`` (default 0.1 s) per job: the share of
  worker time spent on jobs over the steady part, jobs x delay / (workers x window) (target: at
  least 90% at 100 workers), beside the coordinator's view, the median share of workers holding
  a job in its snapshots, and the coordinator's turnaround (:class:`Turnaround`: from a
  worker's answer reaching the pool to that worker's next job leaving it); what is left of a
  worker's wait between two jobs is time on the wire and in the synthetic hosts;
- **real**: refinement throughput with 1 and 2 real workers on this machine
  (``bench/solve.py --sections scaling``).

Output: the tables on stdout, ``bench/results/scale.json`` (a section run again replaces its
rows, the others stay) and the plot ``bench/figures/scale.png`` (with matplotlib).

Usage: ``python bench/scale.py [--sections capacity,utilisation,real] [--runs 3]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.stats import percentile  # noqa: E402
from common.problem import Goal, ProblemInstance, problem_key  # noqa: E402
from common.refinement import ActionRef, Effect, GroundOutcome  # noqa: E402
from tests.coordinator.toy import SCENE, state_of  # noqa: E402

FIGURE = ROOT / "bench" / "figures" / "scale.png"
"""The plot (kept in the repository: ``bench/README.md`` shows it)."""
CAPACITY_TARGET = 2000.0
UTILISATION_TARGET = 0.9

CHAIN_DOMAIN = """
(define (domain chain)
  (:requirements :typing :negative-preconditions :probabilistic-effects)
  (:types coin)
  (:predicates (flipped ?c - coin) (up ?c - coin) (next ?a - coin ?b - coin))
  (:action flip
    :parameters (?a - coin ?b - coin)
    :precondition (and (flipped ?a) (next ?a ?b) (not (flipped ?b)))
    :effect (and (flipped ?b) (probabilistic 0.5 (up ?b)))))
"""


def chain_outcomes(action: ActionRef) -> tuple[GroundOutcome, ...]:
    _, coin = action.args
    return (GroundOutcome("up", 0.5, Effect(add=(f"(flipped {coin})", f"(up {coin})"))),
            GroundOutcome("down", 0.5, Effect(add=(f"(flipped {coin})",))))


def chain_instance(n: int) -> ProblemInstance:
    """``n`` coins flipped in order: ``2**n`` RTL paths, all reaching the goal."""
    coins = " ".join(f"c{i}" for i in range(n + 1))
    init = " ".join(["(flipped c0)"] + [f"(next c{i} c{i + 1})" for i in range(n)])
    text = (f"(define (problem chain-{n}) (:domain chain) (:objects {coins} - coin) "
            f"(:init {init}) (:goal (flipped c{n})))")
    return ProblemInstance(
        domain="chain", name=f"chain-{n}", key=problem_key("chain", f"chain-{n}", {}, 0),
        domain_pddl=CHAIN_DOMAIN, problem_pddl=text, scene=SCENE,
        start=state_of(["(flipped c0)"]), refiners="toy", refiner_params={},
        outcomes=chain_outcomes, domain_sizes={"flip": 2}, goal=Goal(atoms=()),
        open_predicates=())


def _pin(cores: set[int]):
    return lambda: os.sched_setaffinity(0, cores)


class Turnaround:
    """The coordinator's share of a worker's wait between two jobs: from the moment zenoh hands
    the pool a worker's answer (the subscriber's callback) to the moment the pool sends that
    worker its next job, in seconds. Installed around one solve: the pool's inbox queue is
    swapped for one that stamps each answer, and its ``_send`` for one that looks the stamp up."""

    def __init__(self) -> None:
        self.waits: list[float] = []
        self._arrived: dict[str, float] = {}

    def __enter__(self) -> Turnaround:
        import queue
        from types import SimpleNamespace

        import coordinator.worker_pool as pool

        arrived, waits = self._arrived, self.waits

        class StampedQueue(queue.SimpleQueue):
            def put(self, item, block=True, timeout=None):
                if item[0] == "result":
                    arrived[item[1].rsplit("/", 1)[-1]] = time.perf_counter()
                super().put(item, block, timeout)

        send = pool.WorkerPool._send

        def stamped_send(pool_self, worker_id, job, *, scene=True):
            send(pool_self, worker_id, job, scene=scene)
            started = arrived.pop(worker_id, None)
            if started is not None:
                waits.append(time.perf_counter() - started)

        self._restore = (pool.queue, send)
        pool.queue = SimpleNamespace(SimpleQueue=StampedQueue, Empty=queue.Empty)
        pool.WorkerPool._send = stamped_send
        return self

    def __exit__(self, *exc: object) -> None:
        import coordinator.worker_pool as pool

        pool.queue, pool.WorkerPool._send = self._restore


def run_once(workers: int, delay: float, n: int, hosts: int, time_limit: float) -> dict:
    """One solve of ``chain_instance(n)`` with ``workers`` synthetic workers; the figures of its
    steady part."""
    from common.transport import free_tcp_endpoint
    from coordinator.embedded import run_solve
    from coordinator.solve_types import SolveOptions

    endpoint = free_tcp_endpoint()
    others = set(range(os.cpu_count() or 1)) - {0} or {0}
    per_host = [workers // hosts + (1 if i < workers % hosts else 0) for i in range(hosts)]
    processes = [subprocess.Popen(
        [sys.executable, str(ROOT / "bench" / "synthetic_workers.py"), "--connect", endpoint,
         "--workers", str(count), "--delay", str(delay), "--prefix", f"h{i}"],
        preexec_fn=_pin(others), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for i, count in enumerate(per_host) if count]
    samples: list[tuple[float, int, int, float, int]] = []

    def record(snap, _local) -> None:
        samples.append((time.perf_counter(), snap.jobs_done, snap.workers, time.process_time(),
                        snap.jobs_in_flight))

    try:
        with Turnaround() as turnaround:
            summary, _ = run_solve(chain_instance(n), SolveOptions(time_limit=time_limit),
                                   workers=0, listen=[endpoint], on_snapshot=record)
    finally:
        for process in processes:
            process.terminate()
        for process in processes:
            process.wait(timeout=30)
    done = summary["jobs"]["done"]
    start = next(s for s in samples if s[1] >= 0.1 * done)
    end = next(s for s in samples if s[1] >= 0.9 * done)
    window, merged = end[0] - start[0], end[1] - start[1]
    return {"workers": workers, "delay_s": delay, "n": n, "status": summary["status"],
            "coverage": summary["coverage"], "jobs": done, "window_s": window,
            "merged_per_s": merged / window if window > 0 else 0.0,
            "coordinator_cpu": (end[3] - start[3]) / window if window > 0 else 0.0,
            "workers_joined": min(s[2] for s in samples if start[0] <= s[0] <= end[0]),
            "utilisation": merged * delay / (workers * window) if window > 0 else 0.0,
            "leased": statistics.median(s[4] / workers for s in samples
                                        if start[0] <= s[0] <= end[0]),
            "turnarounds": len(turnaround.waits),
            "turnaround_median_s": percentile(turnaround.waits, 0.5),
            "turnaround_p90_s": percentile(turnaround.waits, 0.9),
            "time_s": summary["time_s"]}


def section_capacity(args) -> tuple[list[dict], list[str]]:
    rows = [dict(run_once(args.capacity_workers, 0.0, args.capacity_n, args.hosts,
                          args.time_limit), section="capacity") for _ in range(args.runs)]
    rate = statistics.median(r["merged_per_s"] for r in rows)
    cpu = statistics.median(r["coordinator_cpu"] for r in rows)
    return rows, [
        f"{args.capacity_workers} synthetic workers answering at once, chain of "
        f"{args.capacity_n} flips ({2 ** args.capacity_n} RTL paths), {args.runs} runs:", "",
        "| merged answers/s (median) | coordinator CPU (cores) | target |", "|---:|---:|---:|",
        f"| {rate:,.0f} | {cpu:.2f} | {CAPACITY_TARGET:,.0f} |"]


def section_utilisation(args) -> tuple[list[dict], list[str]]:
    rows = []
    for workers in (int(w) for w in args.utilisation_workers.split(",")):
        for _ in range(args.runs):
            rows.append(dict(run_once(workers, args.delay, args.utilisation_n, args.hosts,
                                      args.time_limit), section="utilisation"))
    lines = [f"Synthetic workers at {args.delay * 1000:.0f} ms per job, chain of "
             f"{args.utilisation_n} flips, {args.runs} runs per row:", "",
             "| workers | utilisation (median) | jobs in flight / workers | merged answers/s "
             "| coordinator CPU (cores) | coordinator turnaround, median / p90 (ms) |",
             "|---:|---:|---:|---:|---:|---:|"]
    for workers in sorted({r["workers"] for r in rows}):
        mine = [r for r in rows if r["workers"] == workers]
        lines.append(
            f"| {workers} | {statistics.median(r['utilisation'] for r in mine):.1%} "
            f"| {statistics.median(r['leased'] for r in mine):.1%} "
            f"| {statistics.median(r['merged_per_s'] for r in mine):,.0f} "
            f"| {statistics.median(r['coordinator_cpu'] for r in mine):.2f} "
            f"| {_ms(mine, 'turnaround_median_s')} / {_ms(mine, 'turnaround_p90_s')} |")
    lines.append(f"\ntarget: at least {UTILISATION_TARGET:.0%} at 100 workers")
    return rows, lines


def _ms(rows: list[dict], key: str) -> str:
    values = [r[key] for r in rows if r.get(key) is not None]
    return f"{1000 * statistics.median(values):.1f}" if values else "-"


def section_real(args) -> tuple[list[dict], list[str]]:
    out_dir = ROOT / "bench" / "results" / "scale-real"
    done = subprocess.run([sys.executable, str(ROOT / "bench" / "solve.py"), "--sections",
                           "scaling", "--runs", str(args.runs), "--out-dir", str(out_dir)],
                          cwd=ROOT, capture_output=True, text=True, check=True,
                          preexec_fn=_pin(set(range(os.cpu_count() or 1))))  # every core
    table = done.stdout.split("## scaling", 1)[-1].strip()
    return [], ["Real workers (`bench/solve.py --sections scaling`):", "", table]


def plot(rows: list[dict], path: Path) -> bool:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    for delay, marker in ((0.0, "s"), (0.1, "o")):
        mine = [r for r in rows if r["delay_s"] == delay]
        if not mine:
            continue
        counts = sorted({r["workers"] for r in mine})
        rate = [statistics.median(r["merged_per_s"] for r in mine if r["workers"] == w)
                for w in counts]
        left.plot(counts, rate, marker=marker, label=f"{delay * 1000:.0f} ms per job")
        if delay > 0:
            used = [statistics.median(r["utilisation"] for r in mine if r["workers"] == w)
                    for w in counts]
            right.plot(counts, used, marker=marker)
    left.axhline(CAPACITY_TARGET, color="gray", linestyle="--", linewidth=0.8)
    left.set(xlabel="synthetic workers", ylabel="merged answers / s", title="one coordinator")
    left.legend()
    right.axhline(UTILISATION_TARGET, color="gray", linestyle="--", linewidth=0.8)
    right.set(xlabel="synthetic workers", ylabel="share of worker time on jobs", ylim=(0, 1.05),
              title="utilisation at 100 ms per job")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sections", default="capacity,utilisation,real",
                        help="comma-separated; none (an empty string) redraws the plot from "
                             "bench/results/scale.json")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--hosts", type=int, default=2, help="synthetic worker processes")
    parser.add_argument("--capacity-workers", type=int, default=50)
    parser.add_argument("--capacity-n", type=int, default=13)
    parser.add_argument("--utilisation-workers", default="50,100,200")
    parser.add_argument("--utilisation-n", type=int, default=13)
    parser.add_argument("--delay", type=float, default=0.1)
    parser.add_argument("--time-limit", type=float, default=600.0)
    args = parser.parse_args(argv)
    os.sched_setaffinity(0, {0})  # the coordinator's core, before zenoh starts its threads
    rows, report = [], []
    for name, section in (("capacity", section_capacity), ("utilisation", section_utilisation),
                          ("real", section_real)):
        if name in args.sections.split(","):
            found, lines = section(args)
            rows += found
            report.append(f"## {name}\n\n" + "\n".join(lines))
            print(report[-1] + "\n", flush=True)
    results = ROOT / "bench" / "results"
    results.mkdir(parents=True, exist_ok=True)
    path = results / "scale.json"
    ran = set(args.sections.split(","))
    try:  # the rows of sections not run this time stay
        kept = [r for r in json.loads(path.read_text())["runs"] if r.get("section") not in ran]
    except (OSError, ValueError, KeyError):
        kept = []
    rows = kept + rows
    path.write_text(json.dumps({
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "python": platform.python_version(), "runs": rows}, indent=1) + "\n")
    if rows and plot(rows, FIGURE):
        print(f"plot: {FIGURE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
