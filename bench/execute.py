"""Execute while refining: the time to reach the goal when the robot starts acting at coverage
0.6 against starting once the policy is fully refined (1.0).

Each run submits a problem to a real ``stamp serve`` (``tests.service.server.Server``: uvicorn,
the scheduler, ``--workers`` zenoh worker processes, default 2; one fresh service per domain)
and at once executes it with :func:`cli.execute_command.execute` (the code of ``stamp execute
--simulate``) at real speed (``--speed``, default 1): the time to the goal is from the
submission to the execution's end, planning and simulated motion included. Seeds ``1..N``
(``--seeds``, default 10) seed both the problem and the outcomes drawn, so the two arms of a
seed follow the same draws; the arms alternate which goes first per seed. A problem still
refining when its execution ends is cancelled before the next run.

The start is relative to the policy's goal probability, as the service takes it (not every
domain reaches the goal with certainty: a UAV's sensor misses): ``start_at`` 0.6 starts once
60% of what can be covered is, 1.0 once the policy is solved.

Per domain and arm: runs, goals reached, the median time to the goal (runs that reached it),
the median time waited for planning and executing, and how often an execution waited at a
node that was not refined yet (``waits`` of the execution's history other than the first
wait, for coverage): runs with such a wait, how many, the median and longest; then the ratio
of the medians (0.6 over 1.0).

Output: the table on stdout and in ``bench/results/execute.md``, every run in
``execute.json``.

Usage: ``python bench/execute.py [--seeds 10] [--workers 2] [--domains cluttered_table,...]
[--speed 1]``
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import platform
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from solve import fmt, median  # noqa: E402

from cli.client_commands import Client  # noqa: E402
from cli.execute_command import HTTP_MARGIN_S, STEP_WAIT_S, ExecutionStopped, execute  # noqa: E402
from tests.service.server import Server  # noqa: E402 - the tests' real-process harness

log = logging.getLogger("bench.execute")

DOMAINS = {
    "cluttered_table": ("clear-delicate-6", {}, "clear-delicate-6"),
    "find_the_can": (None, {}, "find-the-can"),
    "keva": ("tower-12", {"planks": 4}, "tower-4"),
    "aircraft_inspection": ("aircraft-4", {}, "aircraft-4"),
    "dining_table": (None, {}, "dining-table"),
}
"""Domain: (named problem, parameters, label) of each domain with outcomes."""
STARTS = (0.6, 1.0)
"""The fractions of the goal probability at which the robot starts."""
SOLVE_LIMIT_S = 600.0
"""Each problem's time limit, and each execution's."""



def one_run(server: Server, domain: str, seed: int, fraction: float, speed: float) -> dict:
    """Submit, execute, and time one run (see the module docstring)."""
    name, params, label = DOMAINS[domain]
    body = {"domain": domain, "seed": seed, "time_limit": SOLVE_LIMIT_S}
    if name:
        body["problem"] = name
    if params:
        body["params"] = params
    submitted = time.monotonic()
    problem_id = server.submit(**body)
    client = Client(server.url, server.token, timeout=STEP_WAIT_S + HTTP_MARGIN_S)
    row = {"domain": domain, "problem": label, "seed": seed, "start": fraction, "id": problem_id}
    try:
        start_at = fraction
        report = execute(client, problem_id, start_at=start_at, whole_policy=False, seed=seed,
                         speed=speed, max_time=SOLVE_LIMIT_S)
    except (ExecutionStopped, RuntimeError) as exc:
        row.update(error=str(exc), reached_goal=False)
        log.warning("%s seed %d start %g: %s", domain, seed, fraction, exc)
        return row
    finally:
        ended = time.monotonic()
        server.delete(f"/v1/problems/{problem_id}")  # 409 once it has ended: fine
    refinement = [w for w in report["waits"] if w.get("for") == "refinement"]
    view = server.get(f"/v1/problems/{problem_id}").json()
    row.update(
        goal_probability=view.get("goal_probability"), start_at=start_at,
        time_to_end_s=ended - submitted,
        reached_goal=report["reached_goal"], leaf=report["leaf"], steps=report["steps"],
        waited_s=report["waited_s"], executing_s=report["executing_s"],
        coverage_at_start=report["coverage_at_start"],
        refinement_waits=[w["waited_s"] for w in refinement],
        problem_status=view["status"], problem_coverage=view.get("coverage"))
    log.info("%s seed %d start %g: %s in %.1f s (waited %.1f s, executing %.1f s, %d "
             "refinement waits)", label, seed, fraction, report["leaf"], row["time_to_end_s"],
             report["waited_s"], report["executing_s"], len(refinement))
    return row


def table(rows: list[dict], meta: dict) -> list[str]:
    lines = [f"# Execute while refining ({meta['date']}, commit {meta['commit']}, "
             f"{meta['machine']}, {meta['workers']} workers, speed {meta['speed']}, "
             f"{meta['seeds']} seeds)", "",
             "| domain | problem | start | runs | goal | median time to goal s | median "
             "planning wait s | median executing s | runs with refinement waits | refinement "
             "waits | median wait s | max wait s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    ratios = []
    for domain in dict.fromkeys(r["domain"] for r in rows):
        medians = {}
        for start in STARTS:
            rs = [r for r in rows if r["domain"] == domain and r["start"] == start]
            if not rs:
                continue
            goals = [r for r in rs if r.get("reached_goal")]
            waits = [w for r in rs for w in r.get("refinement_waits", ())]
            medians[start] = median([r["time_to_end_s"] for r in goals])
            lines.append(
                f"| {domain} | {rs[0]['problem']} | {start:g} | {len(rs)} | {len(goals)} | "
                f"{fmt(medians[start], 1)} | {fmt(median([r.get('waited_s') for r in rs]), 1)} | "
                f"{fmt(median([r.get('executing_s') for r in rs]), 1)} | "
                f"{sum(1 for r in rs if r.get('refinement_waits'))} | {len(waits)} | "
                f"{fmt(median(waits), 2)} | {fmt(max(waits) if waits else None, 2)} |")
        early, late = medians.get(STARTS[0]), medians.get(STARTS[1])
        ratios.append(f"- {domain}: median time to goal at {STARTS[0]:g} / at {STARTS[1]:g} = "
                      f"{fmt(early / late if early and late else None, 2)}")
    errors = [f"- {r['domain']} seed {r['seed']} start {r['start']:g}: {r['error']}"
              for r in rows if r.get("error")]
    return lines + ["", "Ratios:", *ratios] + (["", "Errors:", *errors] if errors else [])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--domains", default=",".join(DOMAINS),
                        help=f"comma-separated, of {', '.join(DOMAINS)}")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="times the robot's real speed (default 1)")
    parser.add_argument("--out-dir", type=Path, default=ROOT / "bench" / "results")
    args = parser.parse_args(argv)
    domains = args.domains.split(",")
    unknown = [d for d in domains if d not in DOMAINS]
    if unknown or args.seeds < 1 or not (math.isfinite(args.speed) and args.speed > 0):
        parser.error(f"unknown domains {unknown}" if unknown else "--seeds must be at least 1 "
                     "and --speed finite and positive")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()
    meta = {"date": datetime.now(timezone.utc).strftime("%Y-%m-%d"), "commit": commit,
            "machine": f"{platform.machine()}, {__import__('os').cpu_count()} cores",
            "workers": args.workers, "seeds": args.seeds, "speed": args.speed}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for domain in domains:
            with Server(Path(tmp) / f"{domain}.db", workers=args.workers) as server:
                for seed in range(1, args.seeds + 1):
                    order = STARTS if seed % 2 else tuple(reversed(STARTS))
                    rows += [one_run(server, domain, seed, f, args.speed) for f in order]
    lines = table(rows, meta)
    print("\n".join(lines))
    args.out_dir.mkdir(parents=True, exist_ok=True)
    (args.out_dir / "execute.md").write_text("\n".join(lines) + "\n")
    (args.out_dir / "execute.json").write_text(json.dumps({"meta": meta, "runs": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
