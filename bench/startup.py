"""How long a user waits for ``stamp solve find_the_can``: the command run as a user runs it.

Each run is ``python -m cli solve PROBLEM --json`` in a fresh process, from a source tree
(``--trees``, default this repository; give a git worktree of an older commit to compare side by
side: the runs interleave). Three figures per run: ``time_s`` (the solve's own clock, from
submitting the problem), ``to_solved`` (from starting the process until the final progress line,
the moment the status is known) and ``to_exit`` (until the process has stopped its workers and
exited).

Two conditions per tree:

- **warm**: Python's bytecode cache of the tree's modules is in place, as on any machine from
  the second run on (Python writes it on the first; the run that writes it is not counted);
- **cold**: no bytecode cache for the tree (its ``__pycache__`` folders removed and
  ``PYTHONDONTWRITEBYTECODE=1``): every process compiles the project's modules, as here when the
  environment sets ``PYTHONDONTWRITEBYTECODE``.

Usage: ``python bench/startup.py [--runs 7] [--trees . /tmp/base] [--problem find_the_can]``
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("cli", "common", "coordinator", "workers", "domains")


@dataclass(frozen=True)
class StartupRun:
    """One ``stamp solve`` process; times in seconds."""

    tree: str
    condition: str
    status: str
    time_s: float
    to_solved: float
    to_exit: float


def drop_bytecode(tree: Path) -> None:
    """Remove the tree's own bytecode cache (not the installed packages')."""
    for package in PACKAGES:
        for cache in (tree / package).rglob("__pycache__"):
            shutil.rmtree(cache, ignore_errors=True)


def run_once(tree: Path, condition: str, domain: str, workers: int) -> StartupRun:
    """One solve in a fresh process from ``tree``, under ``condition``."""
    env = dict(os.environ)
    env.pop("PYTHONPYCACHEPREFIX", None)
    env["PYTHONPATH"] = str(tree)
    if condition == "cold":
        drop_bytecode(tree)
        env["PYTHONDONTWRITEBYTECODE"] = "1"
    else:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
    command = [sys.executable, "-m", "cli", "solve", domain, "--json", "--workers", str(workers)]
    started = time.perf_counter()
    process = subprocess.Popen(command, cwd=tree, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    to_solved = None
    assert process.stderr is not None and process.stdout is not None
    for line in process.stderr:  # the progress line: the last one is printed once it is over
        if line.startswith("coverage"):
            to_solved = time.perf_counter() - started
    output = process.stdout.read()
    process.wait()
    to_exit = time.perf_counter() - started
    summary = json.loads(output)
    return StartupRun(str(tree), condition, summary["status"], summary["time_s"],
                      to_solved if to_solved is not None else to_exit, to_exit)


def table(runs: list[StartupRun], trees: list[Path]) -> str:
    lines = ["| tree | bytecode | runs | solved | median time_s | median to solved | "
             "median to exit |", "|---|---|---:|---:|---:|---:|---:|"]
    for tree in trees:
        for condition in ("warm", "cold"):
            rs = [r for r in runs if r.tree == str(tree) and r.condition == condition]
            solved = sum(r.status == "solved" for r in rs)
            lines.append(
                f"| {tree.name or tree} | {condition} | {len(rs)} | {solved} | "
                f"{statistics.median(r.time_s for r in rs):.3f} | "
                f"{statistics.median(r.to_solved for r in rs):.3f} | "
                f"{statistics.median(r.to_exit for r in rs):.3f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--trees", type=Path, nargs="+", default=[ROOT])
    parser.add_argument("--domain", default="find_the_can")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out-dir", type=Path, default=ROOT / "bench" / "results")
    args = parser.parse_args(argv)
    trees = [tree.resolve() for tree in args.trees]
    runs: list[StartupRun] = []
    for index in range(args.runs):
        for tree in trees:
            run_once(tree, "warm", args.domain, args.workers)  # writes the cache: not counted
            for condition in ("warm", "cold"):
                run = run_once(tree, condition, args.domain, args.workers)
                runs.append(run)
                print(f"run {index + 1} {tree.name} {condition}: {run.status} time_s "
                      f"{run.time_s:.3f}, solved after {run.to_solved:.3f} s, exit after "
                      f"{run.to_exit:.3f} s", file=sys.stderr, flush=True)
    report = table(runs, trees)
    print(report)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    (args.out_dir / "startup.json").write_text(json.dumps([r.__dict__ for r in runs], indent=1))
    (args.out_dir / "startup.md").write_text(report + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
