"""A coordinator with local workers shuts down cleanly: exit code 0, no hang, quiet output.

Run in a subprocess with a timeout: an unclosed zenoh session (or a worker left behind) would
hang interpreter exit, which a test inside this process could not see.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = """
import json, sys, time
import zenoh
from common.transport import free_tcp_endpoint, session_config
from coordinator.local_workers import LocalWorkers
from coordinator.worker_pool import JobDone, WorkerJoined, WorkerPool
from tests.transport.conftest import example_job

endpoint = free_tcp_endpoint()
with zenoh.open(session_config(listen=[endpoint])) as session, WorkerPool(session) as pool:
    with LocalWorkers(endpoint, 1) as workers:
        while not any(isinstance(e, WorkerJoined) for e in pool.events(20.0)):
            pass
        pool.submit(example_job("last-job"))
        while not any(isinstance(e, JobDone) for e in pool.events(20.0)):
            pass
        pool.submit(example_job("abandoned", problem_key="abandoned"))  # builds a world
        time.sleep(0.1)
        started = time.monotonic()
    closed_s = time.monotonic() - started
print(json.dumps({"returncodes": workers.returncodes(), "close_s": closed_s}))
"""


def test_coordinator_and_local_workers_exit_cleanly():
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(SCRIPT)], capture_output=True,
                          text=True, timeout=60, cwd=ROOT, check=False)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["returncodes"] == [0]  # SIGTERM, job abandoned or finished, session closed
    assert report["close_s"] < 3.0
    for noise in ("Traceback", "nanobind", "pybullet build time"):
        assert noise not in done.stderr


IDLE_SCRIPT = """
import sys
from pathlib import Path
import zenoh
from common.transport import free_tcp_endpoint, session_config
from coordinator.local_workers import LocalWorkers
from coordinator.worker_pool import WorkerJoined, WorkerPool

endpoint = free_tcp_endpoint()
with zenoh.open(session_config(listen=[endpoint])) as session, WorkerPool(session) as pool:
    with LocalWorkers(endpoint, 1, log_dir=Path(sys.argv[1]), verbose=True) as workers:
        while not any(isinstance(e, WorkerJoined) for e in pool.events(20.0)):
            pass
print(workers.returncodes())
"""


def test_an_idle_worker_stops_in_its_wait_for_a_job_not_at_the_next_poll(tmp_path):
    """SIGTERM ends an idle worker's wait for a job at once (the handler interrupts it), not
    when the wait's poll period runs out: its log says where the signal found it."""
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(IDLE_SCRIPT), str(tmp_path)],
                          capture_output=True, text=True, timeout=60, cwd=ROOT, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[0]"
    log = (tmp_path / "worker-0.log").read_text()
    assert "SIGTERM received, stopping" in log
    assert "stopped waiting for a job" in log, log
