"""Workers that join from elsewhere: ``stamp worker --connect`` to a coordinator's ``--listen``
endpoint, or both to a zenoh router. Real processes, real zenoh, real refinement."""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import pytest
import zenoh

from common.transport import free_tcp_endpoint, session_config

STAMP = [sys.executable, "-m", "cli"]


def _solve_with_remote_worker(coordinator_args: list[str], worker_endpoint: str) -> dict:
    solve = subprocess.Popen(
        [*STAMP, "solve", "find_the_can", "--seed", "2", "--workers", "0", "--time-limit", "90",
         "--json", "-q", *coordinator_args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    worker = subprocess.Popen([*STAMP, "worker", "--connect", worker_endpoint],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = solve.communicate(timeout=120)
    finally:
        worker.send_signal(signal.SIGTERM)
        worker_out, _ = worker.communicate(timeout=30)
    assert solve.returncode == 0, err
    assert worker.returncode == 0
    assert worker_out == ""  # the worker keeps stdout clean
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_worker_joins_a_listening_coordinator():
    endpoint = free_tcp_endpoint()
    report = _solve_with_remote_worker(["--listen", endpoint], endpoint)
    assert report["status"] == "solved" and report["coverage"] == pytest.approx(1.0)
    assert report["workers"] == 1


@pytest.mark.slow
def test_coordinator_and_worker_meet_through_a_router():
    router_endpoint = free_tcp_endpoint()
    with zenoh.open(session_config(listen=[router_endpoint], mode="router")):
        report = _solve_with_remote_worker(["--connect", router_endpoint], router_endpoint)
    assert report["status"] == "solved" and report["coverage"] == pytest.approx(1.0)


@pytest.mark.slow
def test_stamp_router_routes_and_stops_on_sigterm():
    router_endpoint = free_tcp_endpoint()
    router = subprocess.Popen([*STAMP, "router", "--listen", router_endpoint],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        report = _solve_with_remote_worker(["--connect", router_endpoint], router_endpoint)
    finally:
        router.send_signal(signal.SIGTERM)
        router.communicate(timeout=30)
    assert report["status"] == "solved"
    assert router.returncode == 0


def test_router_mode_is_checked():
    with pytest.raises(ValueError, match="peer, client or router"):
        session_config(mode="satellite")


def test_all_interfaces_listen_means_loopback_for_local_workers():
    from coordinator.embedded import local_endpoint

    assert local_endpoint("tcp/0.0.0.0:7447") == "tcp/127.0.0.1:7447"
    assert local_endpoint("tcp/10.1.2.3:7000") == "tcp/10.1.2.3:7000"


@pytest.mark.slow
def test_two_coordinators_share_one_router_and_its_workers_without_crossing():
    """Two solves behind one router, two workers for both: each coordinator hears only the
    answers to its own jobs (its own result key), and a worker holds one job at a time."""
    router_endpoint = free_tcp_endpoint()
    with zenoh.open(session_config(listen=[router_endpoint], mode="router")):
        solves = [subprocess.Popen(
            [*STAMP, "solve", "cluttered_table", "--problem", "clear-delicate-4", "--seed", str(s),
             "--workers", "0", "--connect", router_endpoint, "--time-limit", "120", "--json",
             "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for s in (1, 2)]
        workers = [subprocess.Popen([*STAMP, "worker", "--connect", router_endpoint],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                   for _ in range(2)]
        try:
            results = [solve.communicate(timeout=180) for solve in solves]
        finally:
            for worker in workers:
                worker.send_signal(signal.SIGTERM)
                worker.communicate(timeout=30)
    for solve, (out, err) in zip(solves, results):
        assert solve.returncode == 0, err
        report = json.loads(out.strip().splitlines()[-1])
        assert report["status"] == "solved" and report["coverage"] == pytest.approx(1.0)
        assert report["jobs"]["foreign"] == 0, report["jobs"]  # no answer of the other's
        assert report["jobs"]["stale"] == 0, report["jobs"]
        assert "unusable answer" not in err
        assert report["workers"] == 2
