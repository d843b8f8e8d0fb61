"""Parse and ground every PPDDL benchmark file; report the time of each and the slowest.

Target: under 1 s per file on this 2-core machine. Prints a table of the slowest files and
writes ``bench/results/grounding.md`` and ``.json``. ``actions`` counts every ground action,
``families`` the groups of them grounded lazily (effect-only parameters, see ``common.grounding``);
``--eager`` grounds those eagerly too, to compare.

    .venv/bin/python bench/grounding.py [--ppddl-root ../shared/ppddl] [--top 15] [--only rectangle]
"""

from __future__ import annotations

import argparse
import json
import re
import signal
import statistics
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from common.grounding import ground
from common.ppddl import load

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Row:
    """One file: parse and ground times, and the size of the grounded task."""

    problem: str
    parse_s: float
    ground_s: float
    atoms: int
    actions: int
    families: int

    @property
    def total_s(self) -> float:
        return float("inf") if self.ground_s == float("inf") else self.parse_s + self.ground_s


def problem_files(root: Path) -> list[tuple[str, list[Path]]]:
    """Each problem with the files to load: its folder's domain unless it carries its own."""
    result = []
    for folder in sorted(p for p in root.glob("*/*") if p.is_dir()):
        for problem in sorted(folder.glob("p*.pddl")):
            text = problem.read_text()
            if "(" not in text:  # a flattened symbolic link to a file counted elsewhere
                continue
            files = [problem]
            if not re.search(r"\(\s*define\s*\(\s*domain", text, re.IGNORECASE):
                files.insert(0, folder / "domain.pddl")
            result.append((str(problem.relative_to(root)), files))
    return result


class _Timeout(Exception):
    pass


def _alarm(signum, frame):  # the signal handler signature
    raise _Timeout


def measure(name: str, files: list[Path], limit_s: int, lazy: bool = True) -> Row:
    """Times of one file; a file over ``limit_s`` seconds gets an infinite time and -1 sizes."""
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(limit_s)
    start = time.perf_counter()
    try:
        parsed = load(files)
        parsed_at = time.perf_counter()
        task = ground(parsed, lazy=lazy)
        done = time.perf_counter()
    except _Timeout:
        return Row(name, float("nan"), float("inf"), -1, -1, -1)  # no split of the time is known
    finally:
        signal.alarm(0)
    return Row(name, parsed_at - start, done - parsed_at, len(task.atoms), len(task.actions),
               len(task.actions.families))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ppddl-root", type=Path, default=ROOT.parent / "shared" / "ppddl")
    parser.add_argument("--top", type=int, default=15, help="rows to print, slowest first")
    parser.add_argument("--limit", type=int, default=60, help="seconds per file before giving up")
    parser.add_argument("--out", type=Path, default=None,
                        help="folder for grounding.md/.json (default bench/results, for a full lazy run only)")
    parser.add_argument("--only", default="", help="measure only the problems whose name contains this")
    parser.add_argument("--eager", action="store_true", help="ground effect-only parameters eagerly too")
    args = parser.parse_args(argv)
    rows = [measure(name, files, args.limit, lazy=not args.eager)
            for name, files in problem_files(args.ppddl_root) if args.only in name]
    rows.sort(key=lambda r: r.total_s, reverse=True)
    totals = [r.total_s for r in rows]
    lines = [
        (f"{len(rows)} files; median {statistics.median(totals):.3f} s, max {totals[0]:.3f} s, "
         f"{sum(t > 1.0 for t in totals)} over 1 s, {sum(t == float('inf') for t in totals)} over {args.limit} s"),
        "",
        "| problem | parse s | ground s | total s | atoms | actions | families |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [f"| {r.problem} | {r.parse_s:.3f} | {r.ground_s:.3f} | {r.total_s:.3f} | {r.atoms} | {r.actions} "
              f"| {r.families} |" for r in rows[:args.top]]
    print("\n".join(lines))
    out = args.out or (ROOT / "bench" / "results" if not (args.only or args.eager) else None)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "grounding.md").write_text("\n".join(lines) + "\n")
        (out / "grounding.json").write_text(
            json.dumps([asdict(r) | {"total_s": r.total_s} for r in rows], indent=1).replace("Infinity", '"timeout"'))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
