"""Hosts for real: the coordinator and a ``stamp router`` in one Linux network namespace, one
worker in each of two others, joined by veth pairs that the test makes and removes (root only).

A clear-delicate-6 solve runs across them while one worker host's link goes down for longer
than the zenoh lease and comes back, with 50 ms delay and 1% loss on every link where the
kernel has ``netem``. The solve must reach the fault-free coverage (1.0), its policy must
validate, and the cut-off worker must rejoin (see :data:`UP_AFTER_LEFT_S`). The TLS run also
starts a third worker with a wrong password: it is refused, and says so in its log.

Without network namespaces (not root, no ``ip``) the test is skipped, except under ``CI=true``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.transport.certificates import make_certificates

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
STAMP = [sys.executable, "-m", "cli"]
PORT = 7447
PROBLEM, PATHS = "clear-delicate-6", 64
UP_AFTER_LEFT_S = 0.3
"""The link comes back this long after the coordinator dropped the cut worker (at the lease,
3 s), and goes down right after both workers joined: clear-delicate-6 solves in about 8 s on
two workers here, and the rejoin is checked at the coordinator while it still solves (it
does so by 3-4 s here). Should the solve end first, the worker's token back at the router,
where any coordinator sees it, counts as the rejoin."""


@dataclass(frozen=True)
class Host:
    namespace: str
    address: str
    """This host's address on its link to the coordinator's host."""
    coordinator_address: str
    """The coordinator host's address on that link."""
    device: str
    """This host's end of the link."""


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=30)


def _namespaces_possible() -> str | None:
    """Why network namespaces cannot be made here (``None``: they can)."""
    if shutil.which("ip") is None:
        return "no ip command (iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"stamp-probe-{os.getpid()}"
    try:
        _ip("netns", "add", probe)
    except subprocess.CalledProcessError as exc:
        return f"ip netns add failed: {exc.stderr.strip()}"
    _ip("netns", "del", probe)
    return None


@pytest.fixture(scope="module")
def hosts() -> Iterator[tuple[str, list[Host]]]:
    """The coordinator's namespace and two worker hosts, each on its own veth link; netem on
    every link where the kernel has it. Removed afterwards, with whatever still runs in them."""
    why = _namespaces_possible()
    if why is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true but {why}")
        pytest.skip(why)
    tag = f"{os.getpid() % 100000}"
    center = f"stamp-c-{tag}"
    made = [center]
    try:
        _ip("netns", "add", center)
        _ip("-n", center, "link", "set", "lo", "up")
        workers = []
        for k in (1, 2):
            name, here, there = f"stamp-w{k}-{tag}", f"sc{k}-{tag}", f"sw{k}-{tag}"
            _ip("netns", "add", name)
            made.append(name)
            _ip("link", "add", here, "type", "veth", "peer", "name", there)
            _ip("link", "set", here, "netns", center)
            _ip("link", "set", there, "netns", name)
            _ip("-n", center, "addr", "add", f"10.77.{k}.1/24", "dev", here)
            _ip("-n", name, "addr", "add", f"10.77.{k}.2/24", "dev", there)
            for ns, dev in ((center, here), (name, there), (name, "lo")):
                _ip("-n", ns, "link", "set", dev, "up")
            workers.append(Host(name, f"10.77.{k}.2", f"10.77.{k}.1", there))
        _add_netem([(center, f"sc{k}-{tag}") for k in (1, 2)] + [(w.namespace, w.device)
                                                                  for w in workers])
        yield center, workers
    finally:
        for ns in made:
            pids = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True)
            for pid in pids.stdout.split():
                subprocess.run(["kill", "-9", pid], capture_output=True)
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def _add_netem(devices: list[tuple[str, str]]) -> None:
    for ns, dev in devices:
        done = subprocess.run(["ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", dev,
                               "root", "netem", "delay", "50ms", "loss", "1%"],
                              capture_output=True, text=True)
        if done.returncode != 0:
            warnings.warn(f"no tc netem here ({done.stderr.strip()}): links without delay or "
                          "loss", stacklevel=1)
            return


def _start(stack: ExitStack, namespace: str, args: list[str], log: Path,
           stdout: Path | None = None) -> subprocess.Popen:
    """``stamp ARGS`` in ``namespace``: stderr to ``log``, stdout there too or to ``stdout``."""
    err = stack.enter_context(log.open("w"))
    out = err if stdout is None else stack.enter_context(stdout.open("w"))
    process = subprocess.Popen(["ip", "netns", "exec", namespace, *STAMP, *args], cwd=ROOT,
                               stdout=out, stderr=err, text=True)
    stack.callback(_stop, process)
    return process


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _wait_for(path: Path, pattern: str, count: int = 1, timeout: float = 60.0) -> None:
    """Until ``pattern`` is in the log ``path`` ``count`` times; else fail with every log of
    the test's directory (a host's log says why it did not rejoin)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if len(re.findall(pattern, path.read_text())) >= count:
            return
        time.sleep(0.2)
    raise AssertionError(f"no {count} x {pattern!r} in {path.name} after {timeout} s:\n"
                         f"{_logs(path.parent)}")


def _logs(folder: Path) -> str:
    """The end of every log in ``folder`` (a host's log says why it did not rejoin)."""
    return "\n".join(f"--- {log.name}:\n{log.read_text()[-2500:]}"
                     for log in sorted(folder.glob("*.log")))


TOKENS = """
import json, sys
import zenoh
from common.link_security import LinkSecurity
from common.transport import session_config
endpoint, security = sys.argv[1], LinkSecurity(**json.loads(sys.argv[2]))
with zenoh.open(session_config(connect=[endpoint], mode="client", security=security)) as s:
    print(json.dumps(sorted(str(r.ok.key_expr) for r in s.liveliness().get("stamp/**", timeout=3)
                            if r.ok is not None)))
"""


def _tokens(namespace: str, endpoint: str, security: dict) -> list[str]:
    """The liveliness tokens a fresh session in ``namespace`` sees at ``endpoint`` (the
    router), with ``security`` (:class:`LinkSecurity` fields); ``[]`` if it cannot tell."""
    done = subprocess.run(["ip", "netns", "exec", namespace, sys.executable, "-c", TOKENS,
                           endpoint, json.dumps(security)], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    try:
        return json.loads(done.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        return []


def _tokens_seen(center: str, workers: list[Host], proto: str, security: dict) -> str:
    """The tokens seen through the router from the coordinator's host and from each worker
    host (what a failed rejoin looks like from each side)."""
    return "\n".join(
        f"tokens seen from {namespace}: {_tokens(namespace, f'{proto}/{address}:{PORT}', security)}"
        for namespace, address in [(center, "127.0.0.1")] + [(w.namespace, w.coordinator_address)
                                                            for w in workers])


def _rejoined(solve: subprocess.Popen, coordinator_log: Path, center: str, proto: str,
              security: dict, timeout: float = 60.0) -> str:
    """How the cut worker ``host1`` was seen back: ``"coordinator"`` (it joined the solve
    again) or, when the solve had already finished, ``"router"`` (its token is back where any
    coordinator would see it); ``""`` if neither within ``timeout``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if len(re.findall(r"worker host1 joined", coordinator_log.read_text())) >= 2:
            return "coordinator"
        if solve.poll() is not None and "stamp/workers/host1" in _tokens(
                center, f"{proto}/127.0.0.1:{PORT}", security):
            return "router"
        time.sleep(0.5)
    return ""


@pytest.mark.parametrize("secure", [False, True], ids=["tcp", "tls-and-password"])
def test_a_solve_across_hosts_survives_a_link_going_down(hosts, tmp_path, secure):
    center, workers = hosts
    proto = "tls" if secure else "tcp"
    router_args, coordinator_args, worker_args = [], [], []
    client: dict = {}  # the security of a session that lists tokens
    if secure:
        tls = make_certificates(tmp_path, ["127.0.0.1"] + [w.coordinator_address
                                                            for w in workers])
        (tmp_path / "users").write_text("coordinator:c-secret\nworker:w-secret\n")
        (tmp_path / "coordinator.pw").write_text("c-secret\n")
        (tmp_path / "worker.pw").write_text("w-secret\n")
        (tmp_path / "wrong.pw").write_text("guess\n")
        router_args = ["--tls-cert", str(tls.cert), "--tls-key", str(tls.key),
                       "--users-file", str(tmp_path / "users")]
        coordinator_args = ["--tls-ca", str(tls.ca), "--user", "coordinator",
                            "--password-file", str(tmp_path / "coordinator.pw")]
        worker_args = ["--tls-ca", str(tls.ca), "--user", "worker"]
        client = {"ca": str(tls.ca), "user": "worker",
                  "password_file": str(tmp_path / "worker.pw")}
    policy = tmp_path / "policy.json"
    with ExitStack() as stack:
        _start(stack, center, ["-v", "router", "--listen", f"{proto}/0.0.0.0:{PORT}",
                               *router_args], tmp_path / "router.log")
        coordinator_log = tmp_path / "coordinator.log"
        solve = _start(stack, center, [
            "-v", "solve", "cluttered_table", "--problem", PROBLEM, "--seed", "1",
            "--workers", "0", "--connect", f"{proto}/127.0.0.1:{PORT}", "--time-limit", "240",
            "--out", str(policy), "--json", "-q", *coordinator_args], coordinator_log,
            stdout=tmp_path / "summary.json")
        for k, host in enumerate(workers, start=1):
            password = ["--password-file", str(tmp_path / "worker.pw")] if secure else []
            _start(stack, host.namespace, [
                "-v", "worker", "--connect", f"{proto}/{host.coordinator_address}:{PORT}",
                "--worker-id", f"host{k}", *worker_args, *password], tmp_path / f"host{k}.log")
        if secure:
            intruder_log = tmp_path / "intruder.log"
            _start(stack, workers[1].namespace, [
                "worker", "--connect", f"tls/{workers[1].coordinator_address}:{PORT}",
                "--worker-id", "intruder", *worker_args, "--password-file",
                str(tmp_path / "wrong.pw")], intruder_log)
        _wait_for(coordinator_log, r"worker host1 joined")
        _wait_for(coordinator_log, r"worker host2 joined")
        time.sleep(0.2)  # the solve is under way
        cut = workers[0]
        _ip("-n", cut.namespace, "link", "set", cut.device, "down")
        _wait_for(coordinator_log, r"worker host1 left", timeout=30)
        time.sleep(UP_AFTER_LEFT_S)
        _ip("-n", cut.namespace, "link", "set", cut.device, "up")
        rejoined = _rejoined(solve, coordinator_log, center, proto, client)
        if not rejoined:
            pytest.fail(f"host1 not back within 60 s:\n{_logs(tmp_path)}\n"
                        f"{_tokens_seen(center, workers, proto, client)}")
        solve.wait(timeout=300)
        log_text = coordinator_log.read_text()
        assert solve.returncode == 0, log_text[-3000:]
        summary = json.loads((tmp_path / "summary.json").read_text())
        if secure:
            _wait_for(intruder_log, r"refused this worker", timeout=30)
            assert "worker intruder joined" not in log_text
    assert summary["status"] == "solved" and summary["coverage"] == pytest.approx(1.0)
    if rejoined == "coordinator":
        assert "worker host1 joined" in log_text[log_text.index("worker host1 left"):]
    check = subprocess.run([*STAMP, "validate", "--json", str(policy)], cwd=ROOT,
                           capture_output=True, text=True, timeout=300)
    report = json.loads(check.stdout)
    assert check.returncode == 0 and report["valid"], report["errors"][:3]
    assert report["covered_probability"] == pytest.approx(1.0) and report["paths_checked"] == PATHS
