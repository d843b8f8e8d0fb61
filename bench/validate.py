"""Benchmark of ``stamp validate`` against the solve that wrote the policy.

For each problem (``--problems``, default clear-delicate-6 and clear-delicate-8) and seed
``1..runs``: ``stamp solve ... --out`` with ``--workers`` workers (default 2), then
``stamp validate --json`` on that file with ``--jobs 1`` and with ``--jobs J`` (default 2).
Every figure is the wall time of the command, process start-up included, on the same machine,
one command at a time. The two validations must print the same report; the table gives the
medians and the ratio validate(J jobs) / solve (target: at most 1 on 2 cores).

Output: the table on stdout and ``bench/results/validate.json`` (every run).

Usage: ``python bench/validate.py [--runs 3] [--workers 2] [--jobs 2]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STAMP = [sys.executable, "-m", "cli"]


def _timed(args: list[str]) -> tuple[float, str]:
    start = time.perf_counter()
    done = subprocess.run(STAMP + args, cwd=ROOT, capture_output=True, text=True)
    elapsed = time.perf_counter() - start
    if done.returncode not in (0, 1):
        raise SystemExit(f"stamp {' '.join(args)} failed ({done.returncode}): {done.stderr}")
    return elapsed, done.stdout


def _run(problem: str, seed: int, workers: int, jobs: int, folder: Path) -> dict:
    out = folder / f"{problem}-{seed}.json"
    solve_s, text = _timed(["solve", "cluttered_table", "--problem", problem, "--seed", str(seed),
                            "--workers", str(workers), "--out", str(out), "--json"])
    summary = json.loads(text.strip().splitlines()[-1])
    serial_s, serial = _timed(["validate", "--json", "--jobs", "1", str(out)])
    parallel_s, parallel = _timed(["validate", "--json", "--jobs", str(jobs), str(out)])
    report = json.loads(serial)
    return {"problem": problem, "seed": seed, "status": summary["status"],
            "coverage": summary["coverage"], "solve_s": solve_s, "validate_1_s": serial_s,
            f"validate_{jobs}_s": parallel_s, "same_report": serial == parallel,
            "valid": report["valid"], "paths_checked": report["paths_checked"]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default="clear-delicate-6,clear-delicate-8")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args(argv)
    runs = []
    with tempfile.TemporaryDirectory() as folder:
        for problem in args.problems.split(","):
            for seed in range(1, args.runs + 1):
                run = _run(problem, seed, args.workers, args.jobs, Path(folder))
                print(json.dumps(run), file=sys.stderr)
                runs.append(run)
    parallel_key = f"validate_{args.jobs}_s"
    print(f"| problem | solve s | validate 1 job s | validate {args.jobs} jobs s "
          f"| ratio to solve | same report | valid |")
    print("|---|---:|---:|---:|---:|---|---|")
    for problem in args.problems.split(","):
        mine = [r for r in runs if r["problem"] == problem]

        def median(key: str) -> float:
            return statistics.median(r[key] for r in mine)

        ratio = statistics.median(r[parallel_key] / r["solve_s"] for r in mine)
        print(f"| {problem} | {median('solve_s'):.1f} | {median('validate_1_s'):.1f} "
              f"| {median(parallel_key):.1f} | {ratio:.2f} "
              f"| {all(r['same_report'] for r in mine)} | {all(r['valid'] for r in mine)} |")
    results = ROOT / "bench" / "results" / "validate.json"
    results.write_text(json.dumps({
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "python": platform.python_version(), "workers": args.workers, "jobs": args.jobs,
        "runs": runs}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
