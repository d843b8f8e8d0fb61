"""Motion-planning benchmark: stamp (``plan_motion``) vs pybullet-planning on the cluttered table.

Both planners get the same seeded queries between uniformly random collision-free Panda
configurations in the same PyBullet world (``workers.scenes.cluttered_table``), the same edge
resolution (0.05 rad per joint, max-norm) and the same budget per query. stamp tries the straight
path, then paths through one via point, then OMPL's RRTConnect with a greedy shortcut (see
``workers.motion``). Each uses its own collision function: stamp's ``CollisionChecker`` (one
``performCollisionDetection`` + ``getContactPoints``), pybullet-planning's ``get_collision_fn``
(pairwise ``getClosestPoints``). pybullet-planning plans as its ``birrt`` does (direct path,
then ``rrt_connect`` with random restarts, then ``smooth_path``), run step by step so that its
smoothing is timed on its own.
Every returned path is then re-checked by stamp's checker at the stated resolution; only such
paths count as successes.

Reported per planner: success rate, median / p90 / max time per query (planning plus
simplification, i.e. what a caller waits), simplification time, collision checks per query, and
collision checks per second, both raw (a tight loop over random configurations) and effective
(checks made during planning / planning time). Results go to ``bench/results/motion.md`` and
``.json`` (and ``motion.png`` when matplotlib is installed).

stamp runs twice per query, alternating ``--runs`` times: with its checker's free-space
certificate (``workers.free_space``) and with every state left to PyBullet; per query, the run
of median time is reported.

Usage: ``python bench/motion.py [--queries 100] [--seed 0] [--max-time 10] [--skip-baseline]
[--runs 3]``
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import platform
import random
import statistics
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from workers.collision import CollisionChecker  # noqa: E402
from workers.motion import JOINT_RESOLUTION, path_is_valid, plan_motion  # noqa: E402
from workers.scenes import cluttered_table  # noqa: E402
from workers.world import World, build_world, connect  # noqa: E402

log = logging.getLogger("bench.motion")


@dataclass(frozen=True)
class QueryResult:
    """One planner on one query; times in seconds."""

    query: int
    success: bool
    total_time: float
    cpu_time: float
    simplify_time: float
    checks: int
    waypoints: int
    planner: str = ""


@dataclass(frozen=True)
class Summary:
    """One planner over all queries."""

    planner: str
    queries: int
    success_rate: float
    median_ms: float
    p90_ms: float
    median_cpu_ms: float
    p90_cpu_ms: float
    max_ms: float
    median_simplify_ms: float
    mean_checks: float
    raw_checks_per_s: float
    raw_checks_per_cpu_s: float
    effective_checks_per_s: float


def percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile (q in [0, 100])."""
    ordered = sorted(values)
    k = max(0, math.ceil(q / 100.0 * len(ordered)) - 1)
    return ordered[k]


def sample_queries(checker: CollisionChecker, n: int, seed: int) -> list[tuple[tuple, tuple]]:
    """``n`` (start, goal) pairs of uniformly random collision-free configurations."""
    rng = random.Random(seed)
    limits = checker.world.robot.limits

    def free() -> tuple[float, ...]:
        while True:
            q = tuple(rng.uniform(lo, hi) for lo, hi in limits)
            if not checker(q):
                return q

    return [(free(), free()) for _ in range(n)]


def raw_throughput(collision_fn, configs, min_time: float = 1.0) -> tuple[float, float]:
    """Checks per wall-clock second and per CPU second of ``collision_fn`` over ``configs``."""
    count, t0, c0 = 0, time.perf_counter(), time.process_time()
    while True:
        for q in configs:
            collision_fn(q)
        count += len(configs)
        elapsed = time.perf_counter() - t0
        if elapsed >= min_time:
            return count / elapsed, count / max(1e-9, time.process_time() - c0)


def run_stamp(world: World, queries, max_time: float, certify: bool = True
              ) -> list[QueryResult]:
    """stamp's planner on every query; ``certify``: with the checker's free-space certificate
    (``workers.free_space``), else every state checked by PyBullet."""
    checker = CollisionChecker(world)
    limits = world.robot.limits
    resolution = (JOINT_RESOLUTION,) * len(limits)
    proof = checker.certify if certify else None
    results = []
    for i, (start, goal) in enumerate(queries):
        t0, c0 = time.perf_counter(), time.process_time()
        r = plan_motion(
            start, goal, checker.is_valid, limits, max_time=max_time, seed=i, resolution=resolution,
            certify=proof,
        )
        total, cpu = time.perf_counter() - t0, time.process_time() - c0
        ok = r.solved and path_is_valid(r.path, checker.is_valid, resolution)
        results.append(
            QueryResult(i, ok, total, cpu, r.simplify_time, r.checks, len(r.path), r.planner)
        )
    return results


def _baseline_functions(world: World):
    """pybullet-planning's distance, sample, extend and collision functions for the Panda."""
    import numpy as np
    import pybullet_planning as pp

    pp.set_client(world.client)
    robot = world.robot
    joints = list(robot.joint_indices)
    index = robot.link_index
    disabled = {(index[a], index[b]) for a, b in robot.spec.disabled_collisions}
    obstacles = list(world.bodies.values())
    collision_fn = pp.get_collision_fn(
        robot.body, joints, obstacles=obstacles, self_collisions=True, disabled_collisions=disabled
    )
    distance_fn = pp.get_distance_fn(robot.body, joints)
    sample_fn = pp.get_sample_fn(robot.body, joints)
    extend_fn = pp.get_extend_fn(
        robot.body, joints, resolutions=[JOINT_RESOLUTION] * len(joints), norm=np.inf
    )
    return pp, distance_fn, sample_fn, extend_fn, collision_fn


def _birrt_timed(
    pp_planners, start, goal, distance_fn, sample_fn, extend_fn, collision_fn, max_time: float
):
    """pybullet-planning's ``birrt`` step by step (``random_restarts`` with ``rrt_connect``, its
    defaults), so that its smoothing can be timed apart. Returns (path or None, smoothing s)."""
    check_direct, rrt_connect, smooth_path, restarts, smooth = pp_planners
    t0 = time.perf_counter()
    path = check_direct(start, goal, extend_fn, collision_fn)
    if path is False:  # start or goal in collision for pybullet-planning
        return None, 0.0
    if path is not None:
        return path, 0.0
    for _ in range(restarts + 1):
        remaining = max_time - (time.perf_counter() - t0)
        if remaining <= 0:
            break
        path = rrt_connect(
            start, goal, distance_fn, sample_fn, extend_fn, collision_fn, max_time=remaining
        )
        if path is None:
            continue
        t1 = time.perf_counter()
        path = smooth_path(
            path,
            extend_fn,
            collision_fn,
            max_smooth_iterations=smooth,
            max_time=max(0.0, max_time - (t1 - t0)),
        )
        return path, time.perf_counter() - t1
    return None, 0.0


def run_baseline(world: World, queries, max_time: float) -> tuple[list[QueryResult], object]:
    import numpy as np
    from pybullet_planning.motion_planners.meta import check_direct
    from pybullet_planning.motion_planners.rrt_connect import rrt_connect
    from pybullet_planning.motion_planners.smoothing import smooth_path
    from pybullet_planning.motion_planners.utils import RRT_RESTARTS, RRT_SMOOTHING

    planners = (check_direct, rrt_connect, smooth_path, RRT_RESTARTS, RRT_SMOOTHING)
    pp, distance_fn, sample_fn, extend_fn, collision_fn = _baseline_functions(world)
    checks = [0]

    def counted(q, *args, **kwargs):
        checks[0] += 1
        return collision_fn(q, *args, **kwargs)

    checker = CollisionChecker(world)
    resolution = (JOINT_RESOLUTION,) * len(world.robot.limits)
    results = []
    for i, (start, goal) in enumerate(queries):
        random.seed(i)
        np.random.seed(i)
        checks[0] = 0
        t0, c0 = time.perf_counter(), time.process_time()
        path, smoothing = _birrt_timed(
            planners, start, goal, distance_fn, sample_fn, extend_fn, counted, max_time
        )
        total, cpu = time.perf_counter() - t0, time.process_time() - c0
        ok = path is not None and path_is_valid(
            [tuple(q) for q in path], checker.is_valid, resolution
        )
        results.append(QueryResult(i, ok, total, cpu, smoothing, checks[0], len(path or ())))
    return results, collision_fn


def median_runs(runs: list[list[QueryResult]]) -> list[QueryResult]:
    """Per query, the run of median wall-clock time (the runs of one planner, side by side)."""
    merged = []
    for by_query in zip(*runs):
        ordered = sorted(by_query, key=lambda r: r.total_time)
        merged.append(ordered[len(ordered) // 2])
    return merged


def summarise(name: str, results: list[QueryResult], raw_cps: tuple[float, float]) -> Summary:
    times = [r.total_time for r in results]
    cpu = [r.cpu_time for r in results]
    planned = [r.simplify_time for r in results if r.simplify_time > 0]
    plan_time = sum(r.total_time for r in results)
    return Summary(
        planner=name,
        queries=len(results),
        success_rate=sum(r.success for r in results) / len(results),
        median_ms=statistics.median(times) * 1e3,
        p90_ms=percentile(times, 90) * 1e3,
        median_cpu_ms=statistics.median(cpu) * 1e3,
        p90_cpu_ms=percentile(cpu, 90) * 1e3,
        max_ms=max(times) * 1e3,
        median_simplify_ms=statistics.median(planned) * 1e3 if planned else 0.0,
        mean_checks=statistics.mean(r.checks for r in results),
        raw_checks_per_s=raw_cps[0],
        raw_checks_per_cpu_s=raw_cps[1],
        effective_checks_per_s=sum(r.checks for r in results) / plan_time if plan_time else 0.0,
    )


def to_markdown(summaries: list[Summary], meta: dict) -> str:
    header = (
        "| planner | queries | success | median ms | p90 ms | max ms | median / p90 CPU ms "
        "| simplify ms* | checks/query | raw checks/s (per CPU s) | effective checks/s |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    rows = "".join(
        f"| {s.planner} | {s.queries} | {s.success_rate:.0%} | {s.median_ms:.2f} | {s.p90_ms:.2f} "
        f"| {s.max_ms:.1f} | {s.median_cpu_ms:.2f} / {s.p90_cpu_ms:.2f} "
        f"| {s.median_simplify_ms:.2f} | {s.mean_checks:.0f} "
        f"| {s.raw_checks_per_s:,.0f} ({s.raw_checks_per_cpu_s:,.0f}) "
        f"| {s.effective_checks_per_s:,.0f} |\n"
        for s in summaries
    )
    notes = "\n".join(f"- {k}: {v}" for k, v in meta.items())
    notes += (
        "\n- simplify ms*: median simplification (stamp) / smoothing (pybullet-planning) time over"
        " the queries that needed the planner (direct and via paths are not simplified)"
    )
    return f"# Motion planning benchmark (cluttered table, Panda)\n\n{header}{rows}\n{notes}\n"


def plot(results: dict[str, list[QueryResult]], path: Path) -> bool:
    """CDF of time per query for each planner; ``False`` if matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, rs in results.items():
        times = sorted(r.total_time * 1e3 for r in rs if r.success)
        ax.step(times, [(k + 1) / len(rs) for k in range(len(times))], where="post", label=name)
    ax.set_xscale("log")
    ax.set_xlabel("time per query (ms, log)")
    ax.set_ylabel("fraction of queries solved")
    ax.set_title("Panda, cluttered table")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return True


def main(
    queries: int = 100,
    seed: int = 0,
    max_time: float = 10.0,
    skip_baseline: bool = False,
    out_dir: Path = ROOT / "bench" / "results",
    runs: int = 3,
) -> list[Summary]:
    """Run the benchmark, write the result files, return the summaries."""
    client = connect()
    world = build_world(cluttered_table(seed), client)
    checker = CollisionChecker(world)
    pairs = sample_queries(checker, queries, seed)
    configs = [q for pair in pairs for q in pair]

    log.info("stamp: %d queries, %d runs each with and without the certificate", queries, runs)
    with_runs, without_runs = [], []
    for _ in range(runs):  # alternating, so that both see the same machine
        without_runs.append(run_stamp(world, pairs, max_time, certify=False))
        with_runs.append(run_stamp(world, pairs, max_time, certify=True))
    stamp, plain = median_runs(with_runs), median_runs(without_runs)
    raw = raw_throughput(checker, configs)
    summaries = [summarise("stamp, PyBullet checks only", plain, raw),
                 summarise("stamp (direct, via, RRTConnect)", stamp, raw)]
    all_results = {"stamp": stamp, "stamp, PyBullet only": plain}
    same = sum(a.waypoints == b.waypoints and a.success == b.success
               for a, b in zip(stamp, plain))
    if not skip_baseline:
        try:
            import pybullet_planning  # noqa: F401
        except ImportError:
            log.warning(
                "pybullet-planning is not installed (pip install pybullet-planning); "
                "skipping the baseline"
            )
        else:
            log.info("pybullet-planning: %d queries", queries)
            baseline, collision_fn = run_baseline(world, pairs, max_time)
            raw = raw_throughput(collision_fn, configs[:200])
            summaries.append(summarise("pybullet-planning birrt", baseline, raw))
            all_results["pybullet-planning"] = baseline

    meta = {
        "scene": f"cluttered_table(seed={seed}): table, divider, 20 boxes, fixed Panda",
        "queries": f"{queries} pairs of uniform random collision-free configurations (seed {seed})",
        "resolution": f"{JOINT_RESOLUTION} rad per joint, max-norm, both planners",
        "budget": f"{max_time} s per query",
        "runs": f"{runs} per stamp variant, alternating; per query the run of median time",
        "certificate": "stamp's checker proves many states of a long motion free without "
        "PyBullet (workers.free_space); checks/query counts PyBullet checks; "
        f"same path with and without it on {same} of {queries} queries",
        "success": "path found within budget, collision-free (stamp's checker) at the resolution",
        "direct paths (stamp)": sum(r.waypoints == 2 for r in stamp),
        "paths by planner (stamp)": ", ".join(
            f"{name} {sum(r.planner == name for r in stamp)}"
            for name in sorted({r.planner for r in stamp})
        ),
        "machine": f"{platform.machine()}, Python {platform.python_version()}, load average "
        f"{os.getloadavg()[0]:.1f} at the end (wall-clock figures suffer from other processes; "
        "CPU figures less so)",
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "motion.md").write_text(to_markdown(summaries, meta))
    (out_dir / "motion.json").write_text(
        json.dumps(
            {
                "summaries": [asdict(s) for s in summaries],
                "meta": meta,
                "queries": {k: [asdict(r) for r in v] for k, v in all_results.items()},
            },
            indent=1,
        )
    )
    if plot(all_results, out_dir / "motion.png"):
        log.info("wrote %s", out_dir / "motion.png")
    print(to_markdown(summaries, meta))
    return summaries


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--queries", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-time", type=float, default=10.0)
    parser.add_argument("--skip-baseline", action="store_true")
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s", stream=sys.stderr)
    main(args.queries, args.seed, args.max_time, args.skip_baseline, runs=args.runs)
