"""Synthetic workers for ``bench/scale.py``: one process, one zenoh session, many workers.

Each worker speaks the workers' protocol (``common.transport``) to the coordinator: a liveliness
token ``stamp/workers/<id>``, a hello on ``stamp/info/<id>``, jobs on ``stamp/jobs/<id>``, answers
on ``stamp/results/<coordinator>/<id>``. A job is answered ``--delay`` seconds after it arrives
with a valid refinement computed the toy way (what ``tests.coordinator.toy.fake_refine`` gives:
every outcome's successor is its effect applied to the state's atoms, :func:`toy_answer`), so
the coordinator does all of its real work on it. No PyBullet, no OMPL: what is measured is the coordinator and zenoh.

Usage: ``python bench/synthetic_workers.py --connect tcp/127.0.0.1:7447 --workers 50
[--delay 0.1] [--prefix host0]``; runs until SIGTERM or SIGINT.
"""

from __future__ import annotations

import argparse
import heapq
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import msgpack  # noqa: E402
import zenoh  # noqa: E402

from common.refinement import PROTOCOL_VERSION  # noqa: E402
from common.transport import Keys, WorkerHello, session_config  # noqa: E402


def toy_answer(job: dict, delay: float) -> dict:
    """The answer ``tests.coordinator.toy.fake_refine`` gives to the job ``job`` (its wire
    form), built on plain dicts: a synthetic host answers thousands of jobs a second on one
    core, which the dataclasses would not allow. ``tests/test_bench_scale.py`` checks that the
    two agree."""
    start = job["start"]
    text = next((v for n, v in start["flags"] if n == "atoms"), "")
    atoms = set() if not text else {"(" + a for a in text[1:].split(" (")}
    segment = {"held": None, "path": [start["joints"], start["joints"]]}
    concretizations = []
    for step in job["steps"]:
        outcomes, follow = [], atoms
        for o in step["outcomes"]:
            after = (atoms - set(o["effect"]["delete"])) | set(o["effect"]["add"])
            state = dict(start, flags=[["atoms", " ".join(sorted(after))]])
            outcomes.append({"name": o["name"], "probability": o["probability"],
                             "effect": o["effect"], "state": state})
            if o["name"] == step["outcome"]:
                follow = after
        concretizations.append({"action": step["action"], "values": [],
                                "segments": [segment], "outcomes": outcomes})
        atoms = follow
    return {"v": job["v"], "kind": "refinement-result", "job_id": job["job_id"],
            "attempt": job["attempt"], "status": "refined",
            "concretizations": concretizations, "failure": None,
            "samples_per_depth": [], "time_s": delay,
            "scenes": [job["scene_digest"]]}


class Answers:
    """A thread that puts each answer when its time comes (a heap of due times)."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self._due: list[tuple[float, int, str, bytes]] = []
        self._lock = threading.Condition()
        self._seq = 0
        self.answered = 0
        self._thread = threading.Thread(target=self._run, name="answers", daemon=True)
        self._thread.start()

    def at(self, when: float, key: str, payload: bytes) -> None:
        with self._lock:
            self._seq += 1
            heapq.heappush(self._due, (when, self._seq, key, payload))
            self._lock.notify()

    def _run(self) -> None:
        while True:
            with self._lock:
                while not self._due or self._due[0][0] > time.monotonic():
                    self._lock.wait(None if not self._due else self._due[0][0] - time.monotonic())
                _, _, key, payload = heapq.heappop(self._due)
            self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
            self.answered += 1


def serve(connect: list[str], count: int, delay: float, prefix: str,
          stop: threading.Event) -> None:
    """``count`` synthetic workers ``<prefix>-<i>`` until ``stop`` is set."""
    keys = Keys()
    ids = [f"{prefix}-{i}" for i in range(count)]
    hellos = {w: WorkerHello(w, socket.gethostname(), os.getpid(), ("toy",), PROTOCOL_VERSION,
                             time.time()).to_msgpack() for w in ids}
    with zenoh.open(session_config(connect=connect, mode="client")) as session:
        answers = Answers(session)
        jobs = session.declare_subscriber(keys.job("*"), zenoh.handlers.FifoChannel(100_000))
        info = session.declare_queryable(keys.info("*"), zenoh.handlers.FifoChannel(10_000))

        def answer_info() -> None:
            for query in info:
                with query:
                    worker = str(query.key_expr).rsplit("/", 1)[-1]
                    if worker in hellos:
                        query.reply(query.key_expr, hellos[worker])

        threading.Thread(target=answer_info, daemon=True).start()
        tokens = [session.liveliness().declare_token(keys.worker(w)) for w in ids]

        def answer_jobs() -> None:
            for sample in jobs:
                worker = str(sample.key_expr).rsplit("/", 1)[-1]
                if worker not in hellos:
                    continue
                arrived = time.monotonic()
                job = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
                answers.at(arrived + delay, keys.result(job["reply_to"], worker),
                           msgpack.packb(toy_answer(job, delay), use_bin_type=True))

        reader = threading.Thread(target=answer_jobs, daemon=True)
        reader.start()
        while not stop.wait(0.5):
            pass
        for token in tokens:
            token.undeclare()
        jobs.undeclare()
        info.undeclare()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", action="append", required=True)
    parser.add_argument("--workers", type=int, default=50)
    parser.add_argument("--delay", type=float, default=0.1)
    parser.add_argument("--prefix", default=f"synthetic{os.getpid()}")
    args = parser.parse_args(argv)
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    serve(args.connect, args.workers, args.delay, args.prefix, stop)
    return 0


if __name__ == "__main__":
    sys.exit(main())
