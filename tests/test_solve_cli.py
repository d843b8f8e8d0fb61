"""``stamp solve`` end to end: real zenoh on loopback, real worker processes, real PyBullet and
OMPL; the policy file it writes passes ``stamp validate`` with the coverage it reported."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from coordinator.embedded import run_solve
from coordinator.solve_types import SolveOptions
from domains.registry import get_domain

STAMP = [sys.executable, "-m", "cli"]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def stamp(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([*STAMP, *args], capture_output=True, text=True, timeout=timeout,
                          env=ENV)


def last_json(stdout: str) -> dict:
    return json.loads(stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.parametrize("domain, problem, limit, every_path", [
    ("cluttered_table", "cluttered-15", 120, True),
    ("find_the_can", "find-the-can", 60, True),
    # Its plans have a horizon: paths cut off there reach no goal and are never refined.
    ("aircraft_inspection", "aircraft-4", 60, False),
])
def test_solve_then_validate(tmp_path: Path, domain: str, problem: str, limit: int,
                             every_path: bool):
    out = tmp_path / "p.json"
    run = stamp("solve", domain, "--problem", problem, "--seed", "1", "--workers", "2",
                "--time-limit", str(limit), "--json", "--out", str(out))
    assert run.returncode == 0, run.stderr
    report = last_json(run.stdout)
    assert report["status"] == "solved", report
    assert report["coverage"] == pytest.approx(report["goal_probability"])
    if every_path:
        assert report["refined_paths"] == report["total_paths"] > 0
    else:
        assert 0 < report["refined_paths"] < report["total_paths"]
    # Every job came back once, from a worker that kept to the job budget: none lost (no answer
    # within its budget), none answered twice or late (stale), no executor crashed.
    assert (report["jobs"]["lost"], report["jobs"]["stale"], report["crashes"]) == (0, 0, 0), (
        report["jobs"])
    times = [t for t, _ in report["timeline"]]
    coverage = [c for _, c in report["timeline"]]
    assert times == sorted(times) and coverage == sorted(coverage)
    assert coverage[-1] == report["coverage"]
    assert "coverage" in run.stderr and "workers" in run.stderr  # the progress line
    check = stamp("validate", str(out), "--json")
    assert check.returncode == 0, check.stdout + check.stderr
    verdict = last_json(check.stdout)
    assert verdict["valid"] is True, verdict["errors"]
    assert verdict["covered_probability"] == pytest.approx(report["coverage"], abs=1e-9)
    assert verdict["paths_checked"] >= report["refined_paths"]


@pytest.mark.slow
def test_killing_a_worker_does_not_stop_the_solve():
    # clear-delicate-4 has 16 paths, so both workers soon hold a refinement job at once.
    instance = get_domain("cluttered_table").build("clear-delicate-4", seed=1)
    killed = []

    def kill_one_when_both_busy(snap, local):
        if not killed and snap.jobs_in_flight == 2:
            local.kill(0)
            killed.append(snap.elapsed)

    summary, _ = run_solve(instance, SolveOptions(seed=1, time_limit=120.0), workers=2,
                           on_snapshot=kill_one_when_both_busy)
    assert killed, "no moment with two jobs in flight"
    assert summary["jobs"]["lost"] >= 1  # its job went back to the queue...
    assert summary["status"] == "solved", summary  # ...and was refined by the other worker
    assert summary["coverage"] == pytest.approx(1.0)
    assert summary["workers"] == 1


def test_bad_domain_problem_and_parameter_are_exit_code_2():
    for args, words in [
        (["solve", "no_such_domain"], ["no_such_domain", "cluttered_table"]),
        (["solve", "cluttered_table", "--problem", "nope"], ["nope", "cluttered-15"]),
        (["solve", "cluttered_table", "--set", "n_cans=many"], ["n_cans", "many"]),
        (["solve", "cluttered_table", "--set", "whatever=1"], ["whatever"]),
        (["solve", "cluttered_table", "--set", "novalue"], ["KEY=VALUE"]),
    ]:
        run = stamp(*args, "--workers", "0", "--time-limit", "5", timeout=60)
        assert run.returncode == 2, (args, run.stderr)
        assert "Traceback" not in run.stderr
        for word in words:
            assert word in run.stderr, (args, run.stderr)


def test_domains_lists_both_domains_with_problems():
    run = stamp("domains", "--json", timeout=60)
    assert run.returncode == 0, run.stderr
    domains = {d["name"]: d for d in last_json(run.stdout)}
    assert {"aircraft_inspection", "cluttered_table", "find_the_can"} <= set(domains)
    names = {p["name"] for p in domains["cluttered_table"]["problems"]}
    assert {"cluttered-15", "cluttered-20", "cluttered-25"} <= names
    assert any(p["name"] == "find-the-can" for p in domains["find_the_can"]["problems"])
    text = stamp("domains", timeout=60)
    assert "cluttered_table" in text.stdout and "--problem cluttered-15" in text.stdout


def _interrupted(arguments: list[str], when: Callable[[str], bool]) -> tuple[int, str, str]:
    """``stamp solve ARGUMENTS`` sent SIGINT at the first progress line ``when`` accepts (or
    at the end of its output): exit code, stdout and stderr."""
    import signal
    import time

    solve = subprocess.Popen(
        [*STAMP, "solve", *arguments], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, env=ENV,
        # Ctrl-C as a terminal gives it: a run started in the background of a script (CI's
        # `nohup ... &`) inherits SIGINT ignored, and Python then installs no handler for it.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        seen = []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = solve.stderr.readline()
            seen.append(line)
            if not line or when(line):
                break
        solve.send_signal(signal.SIGINT)
        stdout, rest = solve.communicate(timeout=60)
    finally:
        if solve.poll() is None:  # SIGINT ignored: do not leave it running
            solve.kill()
            solve.communicate()
    return solve.returncode, stdout, "".join(seen) + rest


@pytest.mark.slow
def test_ctrl_c_cancels_prints_the_summary_so_far_writes_the_policy_and_exits_130(tmp_path):
    from common.policy_file import read_policy

    out = tmp_path / "p.json"
    # aircraft-8: seconds of refinement, so a path is covered before the last one (on a fast
    # machine clear-delicate-6 is covered whole within the progress line's second). SIGINT
    # once refinement is under way: the progress says a path is covered.
    code, stdout, stderr = _interrupted(
        ["aircraft_inspection", "--problem", "aircraft-8", "--workers", "2", "--time-limit",
         "120", "--json", "--out", str(out)],
        lambda line: " paths " in line and not line.split(" paths ")[1].startswith("0/"))
    assert code == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr
    summary = last_json(stdout)
    assert summary["status"] == "cancelled" and summary["coverage"] < 1.0
    policy = read_policy(out)
    assert dict(policy.stats)["status"] == "cancelled"
    assert dict(policy.stats)["coverage"] == summary["coverage"]


def test_ctrl_c_once_the_solve_has_ended_keeps_its_result(tmp_path):
    """SIGINT as soon as the progress shows full coverage (the solve has ended; its workers are
    still stopping): the summary says solved, the policy is written, the exit code is 0, and a
    note says the interrupt came after the end."""
    from common.policy_file import read_policy

    out = tmp_path / "p.json"
    code, stdout, stderr = _interrupted(
        ["find_the_can", "--workers", "2", "--time-limit", "120", "--json", "--out", str(out)],
        lambda line: line.startswith("coverage 1.000 of 1.000"))
    assert code == 0, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr
    summary = last_json(stdout)
    assert summary["status"] == "solved" and summary["coverage"] == 1.0
    assert dict(read_policy(out).stats)["status"] == "solved"
    assert "interrupt: the solve has ended; finishing its output" in stderr


def _one_error_line(run: subprocess.CompletedProcess) -> str:
    assert "Traceback" not in run.stderr, run.stderr
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, run.stderr
    return lines[0]


@pytest.mark.parametrize("out, words", [
    ("/nonexistent/dir/p.json", "there is no directory /nonexistent/dir"),
    ("{tmp}", "is a directory"),
    ("/dev/full", "is not a regular file"),
])
def test_an_out_path_that_cannot_be_written_is_refused_before_solving(tmp_path, out, words):
    out = out.format(tmp=tmp_path)
    run = stamp("solve", "find_the_can", "--workers", "2", "--time-limit", "30", "--out", out,
                timeout=60)
    assert run.returncode == 2
    assert _one_error_line(run) == f"error: --out {out}: {words}"  # no progress: no solve


def test_a_written_policy_leaves_no_temporary_file(tmp_path):
    out = tmp_path / "p.json"
    run = stamp("solve", "find_the_can", "--workers", "2", "--time-limit", "60", "--out",
                str(out), "-q", timeout=120)
    assert run.returncode == 0, run.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["p.json"]


def _taken_port():
    import socket

    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    return taken


@pytest.mark.parametrize("command", ["solve", "serve", "router"])
def test_endpoints_that_are_not_one_or_cannot_be_bound_are_exit_2(command, tmp_path):
    taken = _taken_port()
    port = taken.getsockname()[1]
    extra = {"solve": ["find_the_can", "--workers", "0", "--time-limit", "5"],
             "serve": ["--workers", "0", "--http", "127.0.0.1:0", "--db", str(tmp_path / "x.db")],
             "router": []}[command]
    cases = [("--listen", "garbage", "invalid endpoint 'garbage' (expected PROTOCOL/ADDRESS, "
                                     "e.g. tcp/10.0.0.5:7447)"),
             ("--listen", "tcp/8.8.8.8:7447", "cannot listen on tcp/8.8.8.8:7447: Cannot assign "
                                              "requested address (os error 99)"),
             ("--listen", f"tcp/127.0.0.1:{port}", f"cannot listen on tcp/127.0.0.1:{port}: "
                                                   "Address already in use (os error 98)")]
    if command != "router":
        cases.append(("--connect", "garbage", "invalid endpoint 'garbage' (expected "
                                              "PROTOCOL/ADDRESS, e.g. tcp/10.0.0.5:7447)"))
    try:
        for flag, endpoint, message in cases:
            run = stamp(command, *extra, flag, endpoint, timeout=60)
            assert run.returncode == 2, (flag, endpoint, run.stderr)
            assert _one_error_line(run) == f"error: {message}"
    finally:
        taken.close()


@pytest.mark.slow
def test_no_local_workers_says_where_workers_join_and_a_silent_connect_is_reported():
    alone = stamp("solve", "find_the_can", "--workers", "0", "--time-limit", "1", "-q",
                  timeout=60)
    assert alone.returncode == 3  # nobody came: a timeout
    assert re.search(r"no local workers \(--workers 0\): start workers with 'stamp worker "
                     r"--connect tcp/127\.0\.0\.1:\d+'", alone.stderr)
    taken = _taken_port()  # listening, but not zenoh: nobody answers
    silent = f"tcp/127.0.0.1:{taken.getsockname()[1]}"
    taken.close()
    run = stamp("solve", "find_the_can", "--workers", "0", "--connect", silent,
                "--time-limit", "6.5", "-q", timeout=60)
    assert run.returncode == 3
    assert f"nobody answers at {silent} after 5 s (zenoh keeps trying)" in run.stderr
