"""Refined actions per second of one worker, this code against another commit's, side by side.

The batch is the scaling section's of ``bench/solve.py``: the goal-ending RTL paths of a solved
clear-delicate-6 policy (seed 1), refined again from the root with fresh seeds, submitted
through the worker pool to one local worker that is never left waiting for work. Each
measurement runs in a fresh process from a source tree (``--trees``: this repository and, for
the comparison, a git worktree of an older commit), with that tree's own ``bench/solve.py``
functions, so each side measures its own code; the trees alternate, ``--runs`` times.
``--certificate-off`` adds the last tree again with its free-space certificate switched off
(``STAMP_CERTIFICATE=off``, ``workers.free_space``): what the certificate alone is worth.

``--inline`` refines the batch in this process without zenoh (a world cache and the
executor's job handler, exactly what the worker's child runs) with the code of the first of
``--trees``, for a profiler:
``py-spy record -o profile.svg -- python bench/throughput.py --inline --trees /tmp/base``.

Usage: ``python bench/throughput.py --trees /tmp/base . [--runs 5] [--jobs 24] [--certificate-off]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _bench_solve(tree: Path):
    """The tree's ``bench/solve.py`` as a module, with the tree first on the path."""
    sys.path[:0] = [str(tree), str(tree / "bench")]
    import solve as bench_solve  # the tree's own

    return bench_solve


def _batch(tree: Path, problem: str, jobs: int):
    bench_solve = _bench_solve(tree)
    _, solve = bench_solve.solve_once("throughput", "cluttered_table", problem, {}, 1, 2, "pc",
                                      120.0)
    return bench_solve, solve.instance, bench_solve.path_jobs(solve, jobs)


def child(tree: Path, problem: str, jobs: int) -> dict:
    """One measurement with the tree's code: 1 worker on the batch."""
    bench_solve, instance, batch = _batch(tree, problem, jobs)
    row = bench_solve.throughput(instance, batch, 1)
    row["actions"] = sum(len(j.steps) for j in batch)
    return row


def inline(tree: Path, problem: str, jobs: int) -> dict:
    """Refine the batch in this process (no zenoh) with the tree's code: what the worker's
    child does per job."""
    _, _, batch = _batch(tree, problem, jobs)
    from workers.executor import handle_job, warm_up  # the tree's, now first on the path
    from workers.world_cache import WorldCache

    warm_up()
    with WorldCache() as cache:
        handle_job(batch[0].to_msgpack(), cache)  # builds the world, as the warm-up job does
        started, actions = time.perf_counter(), 0
        for job in batch:
            result = handle_job(job.to_msgpack(), cache)
            actions += len(result.concretizations) if result.refined else 0
        elapsed = time.perf_counter() - started
    return {"jobs": len(batch), "refined_actions": actions, "seconds": elapsed,
            "actions_per_s": actions / elapsed}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trees", type=Path, nargs="+", default=[ROOT])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--jobs", type=int, default=24)
    parser.add_argument("--problem", default="clear-delicate-6")
    parser.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--inline", action="store_true")
    parser.add_argument("--certificate-off", action="store_true")
    parser.add_argument("--out-dir", type=Path, default=ROOT / "bench" / "results")
    args = parser.parse_args(argv)
    if args.child is not None:
        print(json.dumps(child(args.child, args.problem, args.jobs)))
        return 0
    if args.inline:
        print(json.dumps(inline(args.trees[0].resolve(), args.problem, args.jobs)))
        return 0
    trees = [tree.resolve() for tree in args.trees]
    variants = [(tree.name, tree, {}) for tree in trees]
    if args.certificate_off:
        variants.append((f"{trees[-1].name} (certificate off)", trees[-1],
                         {"STAMP_CERTIFICATE": "off"}))
    rows = []
    for run in range(args.runs):
        for name, tree, extra in variants:
            env = dict(os.environ, PYTHONPATH=str(tree), **extra)
            out = subprocess.run([sys.executable, __file__, "--child", str(tree), "--problem",
                                  args.problem, "--jobs", str(args.jobs)], cwd=tree, env=env,
                                 capture_output=True, text=True, check=True).stdout
            row = json.loads(out.strip().splitlines()[-1]) | {"tree": name, "run": run}
            rows.append(row)
            print(f"run {run + 1} {name}: {row['actions_per_s']:.1f} refined actions/s "
                  f"({row['refined_actions']} in {row['seconds']:.2f} s)", file=sys.stderr,
                  flush=True)
    lines = ["| tree | runs | median refined actions/s | median s for the batch |",
             "|---|---:|---:|---:|"]
    for name, _, _ in variants:
        rs = [r for r in rows if r["tree"] == name]
        lines.append(f"| {name} | {len(rs)} | "
                     f"{statistics.median(r['actions_per_s'] for r in rs):.1f} | "
                     f"{statistics.median(r['seconds'] for r in rs):.2f} |")
    first = variants[0][0]
    for name, _, _ in variants[1:]:
        paired = [b["actions_per_s"] / a["actions_per_s"]
                  for a, b in zip([r for r in rows if r["tree"] == first],
                                  [r for r in rows if r["tree"] == name])]
        lines.append(f"\n{name} / {first}: median of paired ratios "
                     f"{statistics.median(paired):.2f}")
    report = "\n".join(lines)
    print(report)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    (args.out_dir / "throughput.json").write_text(json.dumps(rows, indent=1))
    (args.out_dir / "throughput.md").write_text(report + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
