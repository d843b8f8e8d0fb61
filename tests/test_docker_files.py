"""The docker files, checked as far as files can be without an engine: the compose file parses,
every service's command is a valid ``stamp`` invocation, workers and coordinator connect where
the router listens, and every path a Dockerfile copies exists."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from cli.main import build_parser

ROOT = Path(__file__).resolve().parent.parent
DOCKER = ROOT / "docker"


def compose() -> dict:
    return yaml.safe_load((DOCKER / "compose.yaml").read_text())


def test_compose_has_router_coordinator_and_workers():
    services = compose()["services"]
    assert {"router", "coordinator", "worker"} <= set(services)
    assert services["worker"]["deploy"]["replicas"] >= 1


def test_every_command_parses_with_the_stamp_cli():
    services = compose()["services"]
    parser = build_parser()
    router = parser.parse_args(services["router"]["command"])
    coordinator = parser.parse_args(services["coordinator"]["command"])
    worker_cmd = ["worker", *services["worker"]["command"]]
    worker = parser.parse_args(worker_cmd)
    port = router.listen[0].rsplit(":", 1)[1]
    assert coordinator.command == "solve" and coordinator.workers == 0
    assert coordinator.connect == [f"tcp/router:{port}"]
    assert worker.connect == [f"tcp/router:{port}"]


def test_dockerfiles_copy_what_exists_and_builds_name_them():
    for name, service in compose()["services"].items():
        build = service.get("build")
        if build:
            assert (DOCKER / build["context"] / build["dockerfile"]).is_file(), name
    for dockerfile in DOCKER.glob("Dockerfile.*"):
        for line in dockerfile.read_text().splitlines():
            match = re.match(r"COPY\s+(.+)\s+\S+$", line)
            if match:
                for source in match.group(1).split():
                    assert (ROOT / source).exists(), (dockerfile.name, source)
    worker = (DOCKER / "Dockerfile.worker").read_text()
    coordinator = (DOCKER / "Dockerfile.coordinator").read_text()
    assert "[worker]" in worker and "[worker]" not in coordinator
