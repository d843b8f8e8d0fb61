"""A real ``stamp serve`` for tests: a subprocess (uvicorn, the scheduler, real zenoh worker
processes), its stderr in a file, its address read from the line it prints first."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Self

import httpx

from common.transport import free_tcp_endpoint

ROOT = Path(__file__).resolve().parents[2]
URL = re.compile(r"stamp serve: (http://\S+)")


class Server:
    """``stamp serve`` on a free HTTP port and a free zenoh port, with ``workers`` local
    workers and the database ``db``; :meth:`start` waits until it has its workers."""

    def __init__(self, db: Path, workers: int = 2, *, token: str | None = None,
                 extra: tuple[str, ...] = (), log: Path | None = None) -> None:
        self.db = db
        self.workers = workers
        self.token = token
        self.extra = extra
        self.log = log or db.with_suffix(".log")
        self.process: subprocess.Popen | None = None
        self.url = ""
        self.http = httpx.Client(timeout=30.0)
        """One client for every request (a new one costs about 40 ms)."""

    def start(self, timeout: float = 60.0) -> Self:
        """Start it and wait until it is ready (it is stopped again if it never is)."""
        try:
            return self._start(timeout)
        except BaseException:
            if self.process is not None and self.process.poll() is None:
                self.kill()
            raise

    def _start(self, timeout: float) -> Self:
        command = [sys.executable, "-m", "cli", "serve", "--http", "127.0.0.1:0",
                   "--listen", free_tcp_endpoint(), "--workers", str(self.workers),
                   "--db", str(self.db), "--log-dir", str(self.db.parent / "worker-logs"),
                   *self.extra]
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        if self.token:
            env["STAMP_TOKEN"] = self.token
        output = self.log.open("ab")
        offset = output.tell()  # a restart appends to the same log: read from here
        self.process = subprocess.Popen(command, cwd=ROOT, env=env, stdin=subprocess.DEVNULL,
                                        stdout=output, stderr=output, start_new_session=True)
        output.close()
        deadline = time.monotonic() + timeout
        while not self.url:
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"stamp serve did not start: {self.log.read_text()[-2000:]}")
            found = URL.search(self.log.read_bytes()[offset:].decode(errors="replace"))
            if found:
                self.url = found.group(1)
            time.sleep(0.05)
        while True:
            try:
                ready = self.get("/readyz")
                if ready.status_code == 200 and ready.json()["workers"] >= self.workers:
                    return self
            except httpx.HTTPError:
                pass
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"stamp serve is not ready: {self.log.read_text()[-2000:]}")
            time.sleep(0.1)

    def headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"} if self.token else {}

    def request(self, method: str, path: str, **kw: Any) -> httpx.Response:
        headers = {**self.headers(), **kw.pop("headers", {})}
        return self.http.request(method, self.url + path, headers=headers, **kw)

    def get(self, path: str, **kw: Any) -> httpx.Response:
        return self.request("GET", path, **kw)

    def post(self, path: str, **kw: Any) -> httpx.Response:
        return self.request("POST", path, **kw)

    def delete(self, path: str, **kw: Any) -> httpx.Response:
        return self.request("DELETE", path, **kw)

    def submit(self, **body: Any) -> str:
        """Submit a problem; its id (the test fails unless the answer is 201)."""
        answer = self.post("/v1/problems", json=body)
        assert answer.status_code == 201, answer.text
        return answer.json()["id"]

    def wait_ended(self, problem_id: str, timeout: float = 120.0) -> dict[str, Any]:
        """The problem once it has ended (polling; the test fails after ``timeout``)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            view = self.get(f"/v1/problems/{problem_id}").json()
            if view["status"] not in ("queued", "running"):
                return view
            time.sleep(0.1)
        raise AssertionError(f"problem {problem_id} still {view['status']} after {timeout} s")

    def stop(self, timeout: float = 20.0) -> int:
        """SIGTERM, and the exit code (SIGKILL if it does not stop in time)."""
        return self._signal(signal.SIGTERM, timeout)

    def kill(self) -> int:
        """SIGKILL: a crash."""
        return self._signal(signal.SIGKILL, 10.0)

    def _signal(self, signum: int, timeout: float) -> int:
        assert self.process is not None
        if self.process.poll() is None:
            self.process.send_signal(signum)
        try:
            return self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            return self.process.wait()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        if self.process is not None and self.process.poll() is None:
            self.stop()
        self.http.close()
