"""The compose file and Dockerfile: structure checks (no Docker engine runs here), plus `docker-compose config`
when that program is installed, and every command the stack runs is a real `artgrid` subcommand."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from client.cli import COMMANDS

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker" / "compose.yaml"
DOCKERFILE = ROOT / "docker" / "Dockerfile"


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    data = yaml.safe_load(COMPOSE.read_text())
    assert isinstance(data, dict)
    return data


def test_four_services(compose: dict[str, Any]) -> None:
    assert set(compose["services"]) >= {"zenoh", "artgrid", "bridge", "sim-arm"}


def test_zenoh_router_image_and_port(compose: dict[str, Any]) -> None:
    zenoh = compose["services"]["zenoh"]
    assert zenoh["image"].startswith("eclipse/zenoh")
    assert any(str(p).endswith("7447:7447") for p in zenoh["ports"])


def test_service_has_volume_port_healthcheck_and_router(compose: dict[str, Any]) -> None:
    svc = compose["services"]["artgrid"]
    assert svc["build"]["dockerfile"] == "docker/Dockerfile"
    assert any(str(v).endswith(":/data") for v in svc["volumes"])
    assert svc["volumes"][0].split(":")[0] in compose["volumes"]
    assert any(str(p).endswith("8000:8000") for p in svc["ports"])
    assert "/healthz" in " ".join(svc["healthcheck"]["test"])
    cmd = svc["command"]
    assert "tcp/zenoh:7447" in cmd and "/data" in cmd
    # Listening on 0.0.0.0 inside the container needs a token (or --insecure): the stack supplies one.
    assert "--insecure" in cmd or "ARTGRID_API_TOKEN" in svc["environment"]


def test_bridge_waits_for_a_healthy_service(compose: dict[str, Any]) -> None:
    bridge = compose["services"]["bridge"]
    assert bridge["depends_on"]["artgrid"]["condition"] == "service_healthy"
    assert "sim-arm" in bridge["depends_on"]


def _artgrid_commands(compose: dict[str, Any]) -> list[list[str]]:
    out = []
    for name, svc in compose["services"].items():
        if name == "zenoh":
            continue
        cmd = svc["command"]
        out.append(cmd if isinstance(cmd, list) else cmd.split())
    return out


def test_every_command_is_a_real_artgrid_subcommand(compose: dict[str, Any]) -> None:
    for cmd in _artgrid_commands(compose):
        assert cmd[0] in COMMANDS, cmd
        proc = subprocess.run(
            [sys.executable, "-m", "client.cli", cmd[0], "--help"], capture_output=True, text=True, timeout=120
        )
        assert proc.returncode == 0, f"artgrid {cmd[0]} --help failed: {proc.stderr[-500:]}"
        # Every long option the stack passes must be one the subcommand documents.
        for arg in cmd[1:]:
            if arg.startswith("--"):
                assert arg in proc.stdout, f"artgrid {cmd[0]} has no option {arg}"


def test_dockerfile_runs_artgrid_as_non_root() -> None:
    text = DOCKERFILE.read_text()
    assert text.startswith("#") or "FROM python:3.11-slim" in text
    assert "FROM python:3.11-slim" in text
    assert "\nUSER artgrid" in text
    assert 'ENTRYPOINT ["artgrid"]' in text


@pytest.mark.skipif(shutil.which("docker-compose") is None, reason="docker-compose is not installed")
def test_docker_compose_config_is_valid() -> None:
    proc = subprocess.run(
        ["docker-compose", "-f", str(COMPOSE), "config", "-q"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
