"""Transport pieces without processes: configuration, keys, worker ids, hello, job handling."""

from __future__ import annotations

import json
import subprocess
import sys

import msgpack
import pytest
import zenoh

from common.refinement import WireFormatError
from common.transport import (
    LEASE_MS,
    Keys,
    WorkerHello,
    free_tcp_endpoint,
    new_worker_id,
    session_config,
    split_worker_id,
)
from tests.transport.conftest import example_job


def test_session_config_is_a_peer_with_explicit_endpoints_and_a_short_lease():
    config = session_config(listen=["tcp/127.0.0.1:7447"], connect=["tcp/10.0.0.1:7447"])
    assert json.loads(config.get_json("mode")) == "peer"
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(config.get_json("connect/endpoints")) == ["tcp/10.0.0.1:7447"]
    assert json.loads(config.get_json("transport/link/tx/lease")) == LEASE_MS == 3000


def test_listening_on_a_taken_endpoint_fails_loudly():
    endpoint = free_tcp_endpoint()
    with zenoh.open(session_config(listen=[endpoint])), pytest.raises(zenoh.ZError, match="in use"):
        zenoh.open(session_config(listen=[endpoint])).close()


def test_free_tcp_endpoint_names_loopback_and_a_port():
    host, port = free_tcp_endpoint().removeprefix("tcp/").rsplit(":", 1)
    assert host == "127.0.0.1" and 0 < int(port) < 65536


def test_keys_live_under_the_namespace_and_give_the_worker_id_back():
    keys = Keys("lab/stamp")
    assert keys.job("w1") == "lab/stamp/jobs/w1"
    assert keys.result("c1", "w1") == "lab/stamp/results/c1/w1"
    assert keys.results_for("c1") == "lab/stamp/results/c1/*"
    assert keys.worker("w1") == "lab/stamp/workers/w1"
    assert keys.busy("w1", "c1") == "lab/stamp/busy/w1/c1"
    assert keys.worker_id_in("lab/stamp/workers/w1", "workers") == "w1"
    assert keys.worker_id_in("stamp/workers/w1", "workers") is None
    assert keys.worker_id_in("lab/stamp/workers/a/b", "workers") is None
    assert keys.pair_in("lab/stamp/results/c1/w1", "results") == ("c1", "w1")
    assert keys.pair_in("lab/stamp/results/w1", "results") is None
    assert keys.pair_in("lab/stamp/busy/w1/c*", "busy") is None
    with pytest.raises(ValueError):
        Keys("stamp/*")


def test_worker_ids_are_host_pid_random_and_unique():
    worker_id = new_worker_id("lab 3.example", 4242)
    host, pid, suffix = split_worker_id(worker_id)
    assert (host, pid, len(suffix)) == ("lab_3.example", 4242, 6)
    assert new_worker_id() != new_worker_id()
    assert split_worker_id("in-process") is None


def test_worker_hello_round_trips_and_refuses_other_versions():
    hello = WorkerHello("w1", "lab3", 42, ("pick_place",), 1, 1700000000.5)
    assert WorkerHello.from_msgpack(hello.to_msgpack()) == hello
    newer = msgpack.unpackb(hello.to_msgpack()) | {"v": 2}
    with pytest.raises(WireFormatError, match="version 2"):
        WorkerHello.from_msgpack(msgpack.packb(newer))


def test_job_payloads_a_worker_cannot_run_get_worker_errors_not_exceptions():
    from workers.executor import handle_job
    from workers.world_cache import WorldCache

    with WorldCache() as cache:
        assert handle_job(b"\xc1", cache) is None
        assert handle_job(msgpack.packb({"v": 1, "kind": "refinement-job"}), cache) is None
        unreadable = handle_job(msgpack.packb({"v": 7, "job_id": "j", "attempt": 2}), cache)
        assert (unreadable.job_id, unreadable.attempt, unreadable.status) == ("j", 2, "failed")
        assert unreadable.failure.reason.startswith("worker error: unreadable job")
        unknown = handle_job(example_job("j", domain="nope").to_msgpack(), cache)
        assert unknown.status == "failed" and unknown.failure.depth is None
        assert unknown.failure.reason.startswith("worker error: UnknownDomainError")


def test_the_coordinator_side_never_imports_the_simulator_or_the_planner():
    code = ("import sys, common.transport, coordinator.worker_pool, coordinator.local_workers; "
            "print('\\n'.join(sys.modules))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True).stdout.split()
    assert not {m for m in loaded if m.split(".")[0] in ("pybullet", "ompl", "workers")}


def test_the_worker_service_never_imports_the_web_stack():
    code = "import sys, workers.service; print('\\n'.join(sys.modules))"
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True).stdout.split()
    assert not {m for m in loaded if m.split(".")[0] in ("fastapi", "uvicorn")}
