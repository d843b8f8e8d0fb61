"""Benchmark of the service (``stamp serve``): many problems on one pool against one after
another, event latency, read throughput under load, and a warm service's time to solve.

Sections (``--sections``, all by default), each on a fresh ``stamp serve`` with ``--workers``
local workers (default 2), its start-up not timed:

- ``makespan``: 10 problems (8 find-the-can seeds, 2 cluttered-15 seeds) submitted at once over
  HTTP, from the first POST to the last end, against the same 10 solved one after another by
  ``stamp solve`` (each its own process, start-up included: what a user of the CLI waits);
- ``sse``: from a snapshot (``at``, when the scheduler published it) to this client reading
  it off the event stream, during two clear-delicate-6 solves;
- ``get``: ``GET /v1/problems/{id}`` while two clear-delicate-8 solves run, with ``wrk``
  (8 connections, 5 s; Debian's ``wrk``) when it is installed, else a Python client;
- ``warm``: a find-the-can problem on a warm service, from its POST to its ``done`` event.

Every figure is a median over ``--runs`` repetitions (default 3), measured in one run of this
script. Output: the table on stdout, ``bench/results/service.md`` and ``service.json``.

Usage: ``python bench/service.py [--runs 3] [--workers 2] [--sections makespan,sse,get,warm]``
"""

from __future__ import annotations

import argparse
import json
import logging
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from datetime import datetime, timezone
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.stats import percentile  # noqa: E402
from cli.client_commands import Client  # noqa: E402
from tests.service.server import Server  # noqa: E402 - the tests' real-process harness

log = logging.getLogger("bench.service")

MIXED = ([dict(domain="find_the_can", seed=s) for s in range(1, 9)]
         + [dict(domain="cluttered_table", problem="cluttered-15", seed=s) for s in (1, 2)])
TARGETS = {"makespan_ratio": 0.6, "sse_median_ms": 20.0, "get_rps": 1000.0,
           "get_p99_ms": 20.0, "warm_median_s": 0.3}


def median(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def sse(server: Server, problem_id: str, on_event) -> None:
    """Read a problem's event stream to its end with ``stamp watch``'s own client, calling
    ``on_event(kind, data, received)``."""
    client = Client(server.url, None, timeout=120.0)
    for _, kind, data in client.events(f"/v1/problems/{problem_id}/events", None):
        on_event(kind, data, time.time())


# -- sections -------------------------------------------------------------------------------------


def sequential(workers: int) -> float:
    """Seconds for ``stamp solve`` to solve :data:`MIXED` one after another."""
    total = 0.0
    for problem in MIXED:
        command = [sys.executable, "-m", "cli", "solve", problem["domain"], "--seed",
                   str(problem["seed"]), "--workers", str(workers), "--json", "-q",
                   "--time-limit", "300"]
        if "problem" in problem:
            command += ["--problem", problem["problem"]]
        started = time.perf_counter()
        done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600)
        total += time.perf_counter() - started
        status = json.loads(done.stdout.splitlines()[-1])["status"]
        if status != "solved":
            log.warning("stamp solve %s: %s", problem, status)
    return total


def concurrent(server: Server) -> tuple[float, int]:
    """Seconds from the first POST of :data:`MIXED` to the last end, and how many solved."""
    started = time.perf_counter()
    ids = [server.submit(time_limit=300, **p) for p in MIXED]
    ended: dict[str, str] = {}
    while len(ended) < len(ids):
        for problem_id in ids:
            if problem_id not in ended:
                status = server.get(f"/v1/problems/{problem_id}").json()["status"]
                if status not in ("queued", "running"):
                    ended[problem_id] = status
        time.sleep(0.01)
    return time.perf_counter() - started, sum(s == "solved" for s in ended.values())


def section_makespan(args, tmp: Path) -> dict:
    rows = []
    for rep in range(args.runs):
        seq = sequential(args.workers)
        with Server(tmp / f"makespan-{rep}.db", workers=args.workers) as server:
            span, solved = concurrent(server)
        rows.append({"sequential_s": seq, "service_s": span, "solved": solved,
                     "ratio": span / seq})
        log.info("makespan %d: service %.2f s, sequential %.2f s", rep, span, seq)
    return {"rows": rows, "sequential_s": median([r["sequential_s"] for r in rows]),
            "service_s": median([r["service_s"] for r in rows]),
            "ratio": median([r["ratio"] for r in rows]),
            "solved": min(r["solved"] for r in rows)}


def section_sse(args, tmp: Path) -> dict:
    lags, held = [], []
    for rep in range(args.runs):
        with Server(tmp / f"sse-{rep}.db", workers=args.workers) as server:
            ids = [server.submit(domain="cluttered_table", problem="clear-delicate-6", seed=s,
                                 time_limit=300) for s in (1, 2)]

            def on_event(kind, data, received):
                if kind == "snapshot" and "at" in data:
                    lags.append((received - data["at"]) * 1000.0)
                    held.append((data["t"] - data["at"]) * 1000.0)

            readers = [threading.Thread(target=sse, args=(server, i, on_event)) for i in ids]
            for reader in readers:
                reader.start()
            for reader in readers:
                reader.join(300)
    return {"snapshots": len(lags), "median_ms": median(lags), "p90_ms": percentile(lags, 0.9),
            "held_median_ms": median(held)}


def _wrk(url: str, seconds: int, connections: int) -> tuple[float, float]:
    out = subprocess.run(["wrk", "-t1", f"-c{connections}", f"-d{seconds}s", "--latency", url],
                         capture_output=True, text=True, timeout=seconds + 30).stdout
    rps = float(re.search(r"Requests/sec:\s+([\d.]+)", out).group(1))
    value, unit = re.search(r"99%\s+([\d.]+)(us|ms|s)", out).groups()
    p99 = float(value) * {"us": 0.001, "ms": 1.0, "s": 1000.0}[unit]
    return rps, p99


def _python_load(url: str, seconds: int, connections: int) -> tuple[float, float]:
    latencies: list[float] = []
    end = time.perf_counter() + seconds

    def client():
        with httpx.Client(timeout=10.0) as http:
            while time.perf_counter() < end:
                t0 = time.perf_counter()
                http.get(url)
                latencies.append((time.perf_counter() - t0) * 1000.0)

    threads = [threading.Thread(target=client) for _ in range(connections)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return len(latencies) / seconds, percentile(latencies, 0.99)


def section_get(args, tmp: Path) -> dict:
    rows = []
    tool = "wrk" if shutil.which("wrk") else "python"
    for rep in range(args.runs):
        with Server(tmp / f"get-{rep}.db", workers=args.workers) as server:
            ids = [server.submit(domain="cluttered_table", problem="clear-delicate-8", seed=s,
                                 time_limit=300) for s in (1, 2)]
            deadline = time.monotonic() + 60
            while server.get(f"/v1/problems/{ids[0]}").json()["coverage"] == 0.0:
                if time.monotonic() > deadline:
                    break
                time.sleep(0.1)
            url = f"{server.url}/v1/problems/{ids[0]}"
            rps, p99 = (_wrk if tool == "wrk" else _python_load)(url, 5, 8)
            running = all(server.get(f"/v1/problems/{i}").json()["status"] == "running"
                          for i in ids)
            rows.append({"rps": rps, "p99_ms": p99, "solves_still_running": running})
            log.info("get %d: %.0f requests/s, p99 %.1f ms", rep, rps, p99)
    return {"tool": tool, "connections": 8, "rows": rows, "rps": median([r["rps"] for r in rows]),
            "p99_ms": median([r["p99_ms"] for r in rows])}


def section_warm(args, tmp: Path) -> dict:
    times = []
    with Server(tmp / "warm.db", workers=args.workers) as server:
        server.wait_ended(server.submit(domain="find_the_can", seed=99))  # worlds built
        for seed in range(1, 10 * args.runs + 1):
            started = time.perf_counter()
            problem_id = server.submit(domain="find_the_can", seed=seed)
            ended = {}
            sse(server, problem_id, lambda kind, data, received: ended.setdefault(
                "at", time.perf_counter()) if kind == "done" else None)
            times.append(ended["at"] - started)
    return {"runs": len(times), "median_s": median(times), "max_s": max(times)}


# -- the report -----------------------------------------------------------------------------------


def fmt(value, spec=".3g"):
    return "-" if value is None else format(value, spec)


def report(results: dict, meta: dict) -> list[str]:
    lines = [f"# bench/service.py ({meta['date']}, commit {meta['commit']}, {meta['machine']}, "
             f"{meta['workers']} workers, medians of {meta['runs']})", "",
             "| measure | measured | target | met |", "|---|---|---|---|"]

    def row(name, value, target, ok):
        lines.append(f"| {name} | {value} | {target} | {'yes' if ok else 'no'} |")

    if "makespan" in results:
        m = results["makespan"]
        row("10 problems at once over HTTP / one after another with stamp solve",
            f"{fmt(m['ratio'], '.2f')} ({fmt(m['service_s'], '.2f')} s vs "
            f"{fmt(m['sequential_s'], '.2f')} s; {m['solved']}/10 solved)",
            f"<= {TARGETS['makespan_ratio']}", m["ratio"] <= TARGETS["makespan_ratio"])
    if "sse" in results:
        s = results["sse"]
        row("snapshot to client, event stream", f"{fmt(s['median_ms'], '.1f')} ms median, "
            f"p90 {fmt(s['p90_ms'], '.1f')} ms ({s['snapshots']} snapshots; held back "
            f"{fmt(s['held_median_ms'], '.1f')} ms median)",
            f"median <= {TARGETS['sse_median_ms']:g} ms",
            s["median_ms"] is not None and s["median_ms"] <= TARGETS["sse_median_ms"])
    if "get" in results:
        g = results["get"]
        row(f"GET /v1/problems/{{id}} during 2 solves ({g['tool']}, {g['connections']} "
            "connections)", f"{fmt(g['rps'], '.0f')} requests/s, p99 {fmt(g['p99_ms'], '.1f')} ms",
            f">= {TARGETS['get_rps']:g}/s, p99 <= {TARGETS['get_p99_ms']:g} ms",
            g["rps"] >= TARGETS["get_rps"] and g["p99_ms"] <= TARGETS["get_p99_ms"])
    if "warm" in results:
        w = results["warm"]
        row("find-the-can on a warm service, POST to done",
            f"{fmt(w['median_s'], '.3f')} s median, max {fmt(w['max_s'], '.3f')} s "
            f"({w['runs']} problems)", f"median <= {TARGETS['warm_median_s']} s",
            w["median_s"] <= TARGETS["warm_median_s"])
    return lines


SECTIONS = {"makespan": section_makespan, "sse": section_sse, "get": section_get,
            "warm": section_warm}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--sections", default=",".join(SECTIONS))
    parser.add_argument("--out-dir", type=Path, default=ROOT / "bench" / "results")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()
    meta = {"date": datetime.now(timezone.utc).strftime("%Y-%m-%d"), "commit": commit,
            "machine": f"{platform.machine()}, {__import__('os').cpu_count()} cores",
            "workers": args.workers, "runs": args.runs}
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.sections.split(","):
            results[name] = SECTIONS[name](args, Path(tmp))
    lines = report(results, meta)
    print("\n".join(lines))
    args.out_dir.mkdir(parents=True, exist_ok=True)
    (args.out_dir / "service.md").write_text("\n".join(lines) + "\n")
    (args.out_dir / "service.json").write_text(json.dumps({"meta": meta, **results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
