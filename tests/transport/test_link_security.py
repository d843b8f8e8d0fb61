"""TLS and user/password on zenoh links, on loopback: what a solve, its local workers, a remote
worker and a router do with the options, and the one-line errors for options that cannot work."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common.link_security import LinkSecurity, LinkSecurityError
from common.transport import free_tcp_endpoint
from tests.transport.certificates import make_certificates

ROOT = Path(__file__).resolve().parents[2]
STAMP = [sys.executable, "-m", "cli"]


@pytest.fixture
def secrets(tmp_path) -> dict[str, str]:
    tls = make_certificates(tmp_path, ["127.0.0.1", "localhost"])
    (tmp_path / "users").write_text("alice:right-horse\n\nbob:battery\n")
    (tmp_path / "alice.pw").write_text("right-horse\n")
    (tmp_path / "wrong.pw").write_text("staple\n")
    return {"ca": str(tls.ca), "cert": str(tls.cert), "key": str(tls.key),
            "users": str(tmp_path / "users"), "alice": str(tmp_path / "alice.pw"),
            "wrong": str(tmp_path / "wrong.pw")}


def _stamp(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*STAMP, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.slow
def test_a_tls_solve_with_passwords_gives_its_local_workers_a_way_in(secrets):
    endpoint = free_tcp_endpoint().replace("tcp/", "tls/")
    run = _stamp("solve", "find_the_can", "--workers", "1", "--time-limit", "60", "--json", "-q",
                 "--listen", endpoint, "--tls-cert", secrets["cert"], "--tls-key", secrets["key"],
                 "--tls-ca", secrets["ca"], "--users-file", secrets["users"],
                 "--user", "alice", "--password-file", secrets["alice"])
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["status"] == "solved" and summary["workers"] == 1


@pytest.mark.slow
def test_a_worker_with_a_wrong_password_is_refused_and_says_so(secrets):
    endpoint = free_tcp_endpoint().replace("tcp/", "tls/")
    router = subprocess.Popen([*STAMP, "router", "--listen", endpoint, "--tls-cert",
                               secrets["cert"], "--tls-key", secrets["key"], "--users-file",
                               secrets["users"]], cwd=ROOT, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    worker = None
    try:
        time.sleep(1.0)
        worker = subprocess.Popen([*STAMP, "worker", "--connect", endpoint, "--tls-ca",
                                   secrets["ca"], "--user", "alice", "--password-file",
                                   secrets["wrong"]], cwd=ROOT, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        time.sleep(4.0)
        worker.send_signal(signal.SIGTERM)
        _, err = worker.communicate(timeout=30)
        assert worker.returncode == 0
        (line,) = [ln for ln in err.splitlines() if "refused" in ln]
        assert f"ERROR workers.service: {endpoint} refused this worker: wrong user or password" \
            in line
    finally:
        if worker is not None and worker.poll() is None:
            worker.kill()
        router.send_signal(signal.SIGTERM)
        router.communicate(timeout=30)
    assert router.returncode == 0


@pytest.mark.parametrize("args, message", [
    (["worker", "--connect", "tls/127.0.0.1:7447", "--user", "alice"],
     "--user and --password-file go together"),
    (["worker", "--connect", "tls/127.0.0.1:7447", "--tls-ca", "/no/such/ca.pem"],
     "--tls-ca /no/such/ca.pem: No such file or directory"),
    (["router", "--listen", "tls/127.0.0.1:0"],
     "listening on tls/127.0.0.1:0 needs --tls-cert and --tls-key"),
    (["solve", "find_the_can", "--workers", "0", "--listen", "tcp/127.0.0.1:0", "--users-file",
      "{bad_users}"], "--users-file {bad_users}:2: expected user:password"),
    (["solve", "find_the_can", "--users-file", "{users}"],
     "local workers need --user and --password-file"),
    (["serve", "--users-file", "{users}", "--http", "127.0.0.1:0"],
     "local workers need --user and --password-file"),
], ids=["user-alone", "missing-ca", "tls-without-cert", "bad-users-file", "solve-locals",
        "serve-locals"])
def test_security_options_that_cannot_work_are_one_line_errors(args, message, secrets, tmp_path):
    bad = tmp_path / "bad-users"
    bad.write_text("alice:right-horse\njust-a-name\n")
    names = {"users": secrets["users"], "bad_users": str(bad)}
    run = _stamp(*[a.format(**names) for a in args], timeout=60)
    assert run.returncode == 2, run.stderr
    (line,) = run.stderr.strip().splitlines()
    assert line.startswith(f"error: {message.format(**names)}")


def test_settings_are_zenoh_keys_with_absolute_paths(secrets):
    security = LinkSecurity(ca=secrets["ca"], cert=secrets["cert"], key=secrets["key"],
                            user="alice", password_file=secrets["alice"],
                            users_file=secrets["users"])
    security.check(listen=["tls/127.0.0.1:7447"])
    settings = security.settings()
    assert settings["transport/auth/usrpwd/user"] == "alice"
    assert settings["transport/auth/usrpwd/password"] == "right-horse"
    assert settings["transport/link/tls/root_ca_certificate"] == secrets["ca"]
    assert settings["transport/link/tls/listen_private_key"] == secrets["key"]
    assert security.worker_arguments() == ["--tls-ca", secrets["ca"], "--user", "alice",
                                           "--password-file", secrets["alice"]]
    with pytest.raises(LinkSecurityError, match="a user name is non-empty, without ':'"):
        LinkSecurity(user="a:b", password_file=secrets["alice"]).check()
