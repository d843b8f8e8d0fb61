"""The service's durable problems: SQLite (stdlib ``sqlite3``, WAL mode) at one file.

One row per submitted problem: its request as submitted, status and times, and once it has
ended its summary, coverage timeline, error and final policy file (``stamp-policy/2`` JSON,
zlib-compressed). The request is written before the submission is acknowledged, so a problem
the service said it took survives a crash; a problem that was ``queued`` or ``running`` when
the service died is queued again at the next start (:meth:`ProblemStore.unfinished`) and
solved from the beginning.

Every thread gets its own connection (``sqlite3`` connections are not shared across threads);
WAL lets readers go on while one writer writes.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
import zlib
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

SCHEMA = """
CREATE TABLE IF NOT EXISTS problems (
    id TEXT PRIMARY KEY,
    seq INTEGER NOT NULL,
    created_at REAL NOT NULL,
    request TEXT NOT NULL,
    status TEXT NOT NULL,
    started_at REAL,
    finished_at REAL,
    summary TEXT,
    timeline TEXT,
    error TEXT,
    policy BLOB
);
CREATE INDEX IF NOT EXISTS problems_status ON problems (status, seq);
"""


class StoreError(RuntimeError):
    """The database cannot be opened or written (the message names the file)."""


@dataclass(frozen=True)
class StoredProblem:
    """A row, without its policy (:meth:`ProblemStore.policy` reads that)."""

    id: str
    seq: int
    created_at: float
    request: dict[str, Any]
    status: str
    started_at: float | None
    finished_at: float | None
    summary: dict[str, Any] | None
    timeline: list[list[float]]
    error: str | None
    has_policy: bool


class ProblemStore:
    """The problems table of the SQLite file at ``path`` (created if it does not exist)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._local = threading.local()
        self._lock = threading.Lock()
        try:
            with self._lock:
                self._connection().executescript(SCHEMA)
        except sqlite3.Error as exc:
            raise StoreError(f"{self.path}: {exc}") from None

    def _connection(self) -> sqlite3.Connection:
        db = getattr(self._local, "db", None)
        if db is None:
            try:
                db = sqlite3.connect(self.path, timeout=10.0, isolation_level=None)
                db.execute("PRAGMA journal_mode=WAL")
                db.execute("PRAGMA synchronous=NORMAL")
            except sqlite3.Error as exc:
                raise StoreError(f"{self.path}: {exc}") from None
            self._local.db = db
        return db

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        db = self._connection()
        with self._lock:
            db.execute("BEGIN IMMEDIATE")
            try:
                yield db
            except BaseException:
                db.execute("ROLLBACK")
                raise
            db.execute("COMMIT")

    # -- writes ---------------------------------------------------------------------------------

    def insert(self, problem_id: str, request: dict[str, Any],
               created_at: float | None = None) -> int:
        """Record a submitted problem (status ``queued``); its sequence number."""
        with self._write() as db:
            seq = db.execute("SELECT COALESCE(MAX(seq), 0) + 1 FROM problems").fetchone()[0]
            db.execute("INSERT INTO problems (id, seq, created_at, request, status) "
                       "VALUES (?, ?, ?, ?, 'queued')",
                       (problem_id, seq, created_at or time.time(), json.dumps(request)))
        return seq

    def started(self, problem_id: str, started_at: float) -> None:
        with self._write() as db:
            db.execute("UPDATE problems SET status = 'running', started_at = ? WHERE id = ?",
                       (started_at, problem_id))

    def requeued(self, problem_id: str) -> None:
        """Back to ``queued`` (a restart found it unfinished): its last run's traces go."""
        with self._write() as db:
            db.execute("UPDATE problems SET status = 'queued', started_at = NULL, "
                       "finished_at = NULL, summary = NULL, timeline = NULL WHERE id = ?",
                       (problem_id,))

    def finished(self, problem_id: str, status: str, summary: dict[str, Any],
                 timeline: Sequence[Sequence[float]], error: str | None,
                 policy_json: bytes | None, finished_at: float | None = None) -> None:
        """Record the end of a problem: status, summary, timeline, error and policy."""
        blob = None if policy_json is None else zlib.compress(policy_json, 6)
        with self._write() as db:
            db.execute("UPDATE problems SET status = ?, finished_at = ?, summary = ?, "
                       "timeline = ?, error = ?, policy = ? WHERE id = ?",
                       (status, finished_at or time.time(), json.dumps(summary),
                        json.dumps([list(p) for p in timeline]), error, blob, problem_id))

    # -- reads ----------------------------------------------------------------------------------

    def get(self, problem_id: str) -> StoredProblem | None:
        row = self._connection().execute(
            f"SELECT {_COLUMNS} FROM problems WHERE id = ?", (problem_id,)).fetchone()
        return None if row is None else _row(row)

    def all(self) -> list[StoredProblem]:
        """Every problem, in submission order."""
        rows = self._connection().execute(f"SELECT {_COLUMNS} FROM problems ORDER BY seq")
        return [_row(r) for r in rows]

    def unfinished(self) -> list[StoredProblem]:
        """The problems that were ``queued`` or ``running``, in submission order."""
        rows = self._connection().execute(
            f"SELECT {_COLUMNS} FROM problems WHERE status IN ('queued', 'running') ORDER BY seq")
        return [_row(r) for r in rows]

    def policy(self, problem_id: str) -> bytes | None:
        """The final policy file (JSON bytes) of an ended problem, if it has one."""
        row = self._connection().execute("SELECT policy FROM problems WHERE id = ?",
                                         (problem_id,)).fetchone()
        if row is None or row[0] is None:
            return None
        return zlib.decompress(row[0])

    def close(self) -> None:
        """Close this thread's connection (others close when their threads end)."""
        db = getattr(self._local, "db", None)
        if db is not None:
            db.close()
            self._local.db = None


_COLUMNS = ("id, seq, created_at, request, status, started_at, finished_at, summary, timeline, "
            "error, policy IS NOT NULL")


def _row(row: tuple) -> StoredProblem:
    return StoredProblem(
        id=row[0], seq=row[1], created_at=row[2], request=json.loads(row[3]), status=row[4],
        started_at=row[5], finished_at=row[6],
        summary=None if row[7] is None else json.loads(row[7]),
        timeline=[] if row[8] is None else json.loads(row[8]), error=row[9],
        has_policy=bool(row[10]))
