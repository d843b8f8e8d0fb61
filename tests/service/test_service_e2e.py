"""The service end to end: ``stamp serve`` (uvicorn in a subprocess) with real zenoh workers,
several problems at once, their event streams, policies that validate (mid-solve too),
cancelling, the command-line clients, and a crash (``kill -9``) followed by a restart."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import httpx
import pytest

from common.policy_file import policy_from_plain
from tests.service.server import ROOT, Server

pytestmark = pytest.mark.slow


def read_events(server: Server, problem_id: str, last_id: int | None = None,
                stop_after: int | None = None) -> list[tuple[int, str, dict]]:
    """``(id, kind, data)`` of a problem's event stream, parsed here from the wire format, until
    the server closes it (or ``stop_after`` events)."""
    headers = {**server.headers(), "Accept": "text/event-stream"}
    if last_id is not None:
        headers["Last-Event-ID"] = str(last_id)
    events: list[tuple[int, str, dict]] = []
    fields: dict[str, str] = {}
    with httpx.stream("GET", f"{server.url}/v1/problems/{problem_id}/events", headers=headers,
                      timeout=httpx.Timeout(10.0, read=60.0)) as stream:
        assert stream.status_code == 200
        assert stream.headers["content-type"].startswith("text/event-stream")
        for line in stream.iter_lines():
            if line.startswith(":"):
                continue
            if line:
                key, _, value = line.partition(": ")
                fields[key] = value
                continue
            if "data" in fields:
                events.append((int(fields["id"]), fields["event"], json.loads(fields["data"])))
                if stop_after is not None and len(events) >= stop_after:
                    return events
            fields = {}
    return events


def validate(policy: dict) -> dict:
    from workers.validate import validate_policy

    return validate_policy(policy_from_plain(policy)).to_plain()


def test_three_problems_at_once_all_solve_streams_are_whole_and_policies_validate(tmp_path):
    with Server(tmp_path / "stamp.db", workers=2) as server:
        requests = [dict(domain="find_the_can", seed=1), dict(domain="find_the_can", seed=2),
                    dict(domain="cluttered_table", problem="cluttered-15", seed=1)]
        ids = [server.submit(time_limit=120, **r) for r in requests]
        streams: dict[str, list] = {}
        readers = [threading.Thread(target=lambda i=i: streams.__setitem__(
            i, read_events(server, i))) for i in ids]
        for reader in readers:
            reader.start()
        for reader in readers:
            reader.join(120)
        for problem_id in ids:
            events = streams[problem_id]
            assert [e[0] for e in events] == list(range(1, len(events) + 1))  # no gaps
            kinds = [e[1] for e in events]
            assert kinds[0] == "status" and kinds[-1] == "done" and "snapshot" in kinds
            done = events[-1][2]
            assert done["status"] == "solved" and done["coverage"] == pytest.approx(1.0)
            coverage = [d["coverage"] for _, k, d in events if k == "snapshot"]
            assert coverage == sorted(coverage) and coverage[-1] == pytest.approx(1.0)
            statuses = [d["status"] for _, k, d in events if k == "status"]
            assert statuses == ["queued", "running", "solved"]
            view = server.get(f"/v1/problems/{problem_id}").json()
            assert view["status"] == "solved" and view["timeline"][-1][1] == pytest.approx(1.0)
            assert view["worker_time_s"] > 0.0
            report = validate(server.get(f"/v1/problems/{problem_id}/policy").json())
            assert report["valid"], report["errors"][:3]
            assert report["covered_probability"] == pytest.approx(view["coverage"])
        # A client that comes after the end still gets the final snapshot, status and done,
        # and one that resumes after an event gets exactly what followed it.
        late = read_events(server, ids[0])
        assert [k for _, k, _ in late][-3:] == ["snapshot", "status", "done"]
        assert late[-1][2]["status"] == "solved"
        resumed = read_events(server, ids[0], last_id=late[-2][0])
        assert [(i, k) for i, k, _ in resumed] == [(late[-1][0], "done")]
        workers = server.get("/v1/workers").json()
        assert len(workers) == 2 and sum(w["jobs_done"] for w in workers) > 0
        assert all(w["state"] == "idle" and w["problem"] is None for w in workers)


def test_a_mid_solve_policy_validates_and_cancelling_stops_the_problem(tmp_path):
    with Server(tmp_path / "stamp.db", workers=2) as server:
        problem_id = server.submit(domain="cluttered_table", problem="clear-delicate-6", seed=1,
                                   time_limit=120)
        first = read_events(server, problem_id, stop_after=3)
        assert [k for _, k, _ in first] == ["status", "snapshot", "status"]
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            view = server.get(f"/v1/problems/{problem_id}").json()
            if 0.0 < view["coverage"] < view["goal_probability"]:
                break
            time.sleep(0.05)
        policy = server.get(f"/v1/problems/{problem_id}/policy").json()
        cancelled = server.delete(f"/v1/problems/{problem_id}")
        assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"
        covered = policy["stats"]["coverage"]
        assert 0.0 < covered < 1.0, "the policy was not taken mid-solve"
        assert any(n["leaf"] == "open" for n in policy["nodes"])
        again = server.delete(f"/v1/problems/{problem_id}")
        assert again.status_code == 409 and "already ended (cancelled)" in again.json()["detail"]
        events = read_events(server, problem_id, last_id=first[-1][0])
        assert events[-1][1] == "done" and events[-1][2]["status"] == "cancelled"
        # Its jobs stop: within the job budget no worker holds one of its jobs any more.
        deadline = time.monotonic() + 30
        while any(w["problem"] == problem_id for w in server.get("/v1/workers").json()):
            assert time.monotonic() < deadline, "a worker still refines a cancelled problem"
            time.sleep(0.1)
        final = server.get(f"/v1/problems/{problem_id}").json()
        assert final["status"] == "cancelled" and final["has_policy"]
        stored = server.get(f"/v1/problems/{problem_id}/policy").json()
        assert stored["stats"]["status"] == "cancelled"
        report = validate(policy)
        assert report["valid"], report["errors"][:3]
        assert report["covered_probability"] == pytest.approx(covered)


def _stamp(*args: str, server: Server, **kw) -> subprocess.CompletedProcess:
    env = dict(os.environ, STAMP_SERVER=server.url, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "cli", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120, **kw)


def test_the_command_line_clients_submit_watch_and_fetch(tmp_path):
    with Server(tmp_path / "stamp.db", workers=2) as server:
        submitted = _stamp("submit", "cluttered_table", "--problem", "clear-delicate-4",
                           "--set", "crush_probability=0.5", "--seed", "2", "--time-limit", "120",
                           server=server)
        assert submitted.returncode == 0, submitted.stderr
        problem_id = submitted.stdout.strip()
        request = server.get(f"/v1/problems/{problem_id}").json()["request"]
        assert request["params"] == {"crush_probability": 0.5} and request["seed"] == 2
        watched = _stamp("watch", problem_id, "--json", server=server)
        assert watched.returncode == 0, watched.stderr
        final = json.loads(watched.stdout.splitlines()[-1])
        assert final["status"] == "solved" and "coverage 1.000 of 1.000" in watched.stderr
        out = tmp_path / "policy.json"
        fetched = _stamp("fetch", problem_id, "--out", str(out), server=server)
        assert fetched.returncode == 0, fetched.stderr
        checked = subprocess.run([sys.executable, "-m", "cli", "validate", str(out), "--json"],
                                 cwd=ROOT, capture_output=True, text=True, timeout=300)
        report = json.loads(checked.stdout.splitlines()[-1])
        assert checked.returncode == 0 and report["valid"]
        assert report["covered_probability"] == pytest.approx(final["coverage"])
        # A solve's status is watch's exit code: a time limit is 3, cancelling is 130.
        slow = _stamp("submit", "cluttered_table", "--problem", "clear-delicate-6",
                      "--time-limit", "0.5", server=server).stdout.strip()
        assert _stamp("watch", slow, "-q", server=server).returncode == 3
        # aircraft-8: several seconds of solving, so the cancel comes while it runs (a
        # clear-delicate-6 can be solved within the second the watcher is given to attach).
        doomed = server.submit(domain="aircraft_inspection", problem="aircraft-8", seed=3,
                               time_limit=120)
        watcher = subprocess.Popen([sys.executable, "-m", "cli", "watch", doomed, "-q"],
                                   cwd=ROOT, env=dict(os.environ, STAMP_SERVER=server.url),
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(0.5)
        assert server.get(f"/v1/problems/{doomed}").json()["status"] in ("queued", "running")
        server.delete(f"/v1/problems/{doomed}")
        assert watcher.wait(60) == 130
        refused = _stamp("submit", "cluttered_table", "--set", "n_cans=99", server=server)
        assert refused.returncode == 2
        assert refused.stderr.strip() == ("error: POST /v1/problems: 422 params.n_cans: "
                                          "parameter 'n_cans': 99 is not in 1..30")
        missing = _stamp("fetch", "nope", "--out", str(out), server=server)
        assert missing.returncode == 2 and "404 Problem nope not found" in missing.stderr


def _pids_alive(pids: list[int]) -> list[int]:
    alive = []
    for pid in pids:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        alive.append(pid)
    return alive


def test_after_kill_9_a_restart_keeps_every_problem_and_finishes_the_unfinished(tmp_path):
    db = tmp_path / "stamp.db"
    first = Server(db, workers=2).start()
    try:
        done_id = first.submit(domain="find_the_can", seed=1, time_limit=60)
        done = first.wait_ended(done_id)
        assert done["status"] == "solved"
        policy = first.get(f"/v1/problems/{done_id}/policy").content
        deadline = time.monotonic() + 30  # its end is stored by the writer thread
        while not first.get(f"/v1/problems/{done_id}").json()["has_policy"]:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        time.sleep(0.5)
        running_id = first.submit(domain="cluttered_table", problem="clear-delicate-5", seed=2,
                                  time_limit=120)
        deadline = time.monotonic() + 60
        while first.get(f"/v1/problems/{running_id}").json()["coverage"] == 0.0:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        worker_pids = [w["pid"] for w in first.get("/v1/workers").json()]
        assert first.kill() == -9
    finally:
        if first.process.poll() is None:
            first.kill()
    deadline = time.monotonic() + 10  # its workers notice their parent is gone
    while _pids_alive(worker_pids):
        assert time.monotonic() < deadline, f"workers {_pids_alive(worker_pids)} outlived it"
        time.sleep(0.1)
    with Server(db, workers=2) as second:
        listed = {p["id"]: p for p in second.get("/v1/problems").json()["items"]}
        assert set(listed) == {done_id, running_id}
        kept = second.get(f"/v1/problems/{done_id}").json()
        assert kept["status"] == "solved" and kept["timeline"] == done["timeline"]
        assert second.get(f"/v1/problems/{done_id}/policy").content == policy
        assert listed[running_id]["status"] in ("queued", "running")
        again = second.wait_ended(running_id)
        assert again["status"] == "solved" and again["coverage"] == pytest.approx(1.0)
        report = validate(second.get(f"/v1/problems/{running_id}/policy").json())
        assert report["valid"] and report["covered_probability"] == pytest.approx(1.0)
        late = read_events(second, done_id)
        assert [k for _, k, _ in late] == ["snapshot", "status", "done"]
