"""The docker files, checked as far as files can be without an engine: the compose file parses,
``docker compose config`` accepts it (and refuses it without a token), every service's command
is a valid ``stamp`` invocation, workers and the service connect where the router listens, the
service keeps its database on a volume and takes its token from the environment, and every path
a Dockerfile copies exists."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from cli.main import build_parser

ROOT = Path(__file__).resolve().parent.parent
DOCKER = ROOT / "docker"


def compose() -> dict:
    return yaml.safe_load((DOCKER / "compose.yaml").read_text())


def test_compose_runs_the_service_with_a_router_and_workers():
    services = compose()["services"]
    assert {"router", "coordinator", "worker"} <= set(services)
    assert services["worker"]["deploy"]["replicas"] >= 1
    coordinator = services["coordinator"]
    assert coordinator["command"][0] == "serve"
    assert "8000:8000" in coordinator["ports"]
    assert coordinator["environment"]["STAMP_TOKEN"].startswith("${STAMP_TOKEN:?")
    volume, mount = coordinator["volumes"][0].split(":")
    assert volume in compose()["volumes"] and mount == "/data"


def test_every_command_parses_with_the_stamp_cli():
    services = compose()["services"]
    parser = build_parser()
    router = parser.parse_args(services["router"]["command"])
    serve = parser.parse_args(services["coordinator"]["command"])
    worker = parser.parse_args(["worker", *services["worker"]["command"]])
    port = router.listen[0].rsplit(":", 1)[1]
    assert serve.command == "serve" and serve.workers == 0
    assert serve.http == ("0.0.0.0", 8000) and str(serve.db).startswith("/data/")
    assert serve.connect == [f"tcp/router:{port}"]
    assert worker.connect == [f"tcp/router:{port}"]


def _compose_command() -> list[str] | None:
    docker = shutil.which("docker")
    if docker and subprocess.run([docker, "compose", "version"], capture_output=True).returncode == 0:
        return [docker, "compose"]
    legacy = shutil.which("docker-compose")
    return [legacy] if legacy else None


def test_docker_compose_config_accepts_the_file_and_wants_a_token():
    command = _compose_command()
    if command is None:
        if os.environ.get("CI") == "true":
            pytest.fail("neither 'docker compose' nor 'docker-compose' is installed (CI=true)")
        pytest.skip("neither 'docker compose' nor 'docker-compose' is installed")
    args = [*command, "-f", str(DOCKER / "compose.yaml"), "config"]
    env = {k: v for k, v in os.environ.items() if k != "STAMP_TOKEN"}
    ok = subprocess.run(args, capture_output=True, text=True, timeout=60,
                        env=env | {"STAMP_TOKEN": "t0ken"})
    assert ok.returncode == 0, ok.stderr
    resolved = yaml.safe_load(ok.stdout)
    assert resolved["services"]["coordinator"]["environment"]["STAMP_TOKEN"] == "t0ken"
    missing = subprocess.run(args, capture_output=True, text=True, timeout=60, env=env)
    assert missing.returncode != 0 and "set STAMP_TOKEN" in missing.stderr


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
