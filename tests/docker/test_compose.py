"""The compose file and Dockerfile: structure checks (no Docker engine runs here), plus `docker-compose config`
when that program is installed, and every command the stack runs is a real `artgrid` subcommand."""

from __future__ import annotations

import re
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


def _serving(compose: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {n: svc for n, svc in compose["services"].items() if (svc.get("command") or [""])[0] == "serve"}


def test_service_has_volume_port_healthcheck_and_router(compose: dict[str, Any]) -> None:
    svc = compose["services"]["artgrid"]
    assert svc["build"]["dockerfile"] == "docker/Dockerfile"
    assert any(str(v).endswith(":/data") for v in svc["volumes"])
    assert svc["volumes"][0].split(":")[0] in compose["volumes"]
    assert any(str(p).endswith("8000:8000") for p in svc["ports"])
    cmd = svc["command"]
    assert "tcp/zenoh:7447" in cmd and "/data" in cmd


def test_every_instance_reads_its_token_from_the_secret_file(compose: dict[str, Any]) -> None:
    """The token is a file the host keeps and reads back; there is no default token to fall back to."""
    assert compose["secrets"]["artgrid_token"]["file"] == "./artgrid-token"
    assert "change-me" not in COMPOSE.read_text() and "ARTGRID_API_TOKEN" not in COMPOSE.read_text()
    for name, svc in _serving(compose).items():
        cmd = svc["command"]
        assert "artgrid_token" in svc["secrets"], name
        assert cmd[cmd.index("--token-file") + 1] == "/run/secrets/artgrid_token", name
        assert "--insecure" not in cmd and "ARTGRID_API_TOKEN" not in svc.get("environment", {}), name
    assert "/docker/artgrid-token" in (ROOT / ".gitignore").read_text().splitlines()


def test_a_missing_or_empty_token_file_refuses_to_start(tmp_path: Path) -> None:
    """What the service does when the secret is absent or empty: one line naming the flag, exit 2, no server."""
    empty = tmp_path / "empty"
    empty.write_text("\n")
    for token_file in (tmp_path / "absent", empty):
        proc = subprocess.run(
            [sys.executable, "-m", "client.cli", "serve", "--host", "0.0.0.0", "--port", "1", "--no-zenoh",
             "--data-dir", str(tmp_path / "d"), "--token-file", str(token_file)],
            capture_output=True, text=True, timeout=60, env={"PATH": "/usr/bin:/bin"},
        )
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and "--token-file" in lines[0], proc.stderr
    assert not (tmp_path / "d").exists()


def test_router_has_a_health_check_and_everyone_waits_for_it(compose: dict[str, Any]) -> None:
    zenoh = compose["services"]["zenoh"]
    probe = " ".join(zenoh["healthcheck"]["test"])
    assert "127.0.0.1:8000" in probe and "--rest-http-port" in zenoh["command"]
    for name, svc in compose["services"].items():
        if name != "zenoh" and any("tcp/zenoh:7447" in str(a) for a in svc.get("command", [])):
            assert svc["depends_on"]["zenoh"]["condition"] == "service_healthy", name


def test_health_checks_ask_readyz(compose: dict[str, Any]) -> None:
    for name, svc in _serving(compose).items():
        probe = " ".join(svc["healthcheck"]["test"])
        assert "/readyz" in probe and "/healthz" not in probe, name


def test_router_image_has_the_python_packages_minor_version(compose: dict[str, Any]) -> None:
    from importlib.metadata import version

    tag = compose["services"]["zenoh"]["image"].split(":", 1)[1]
    major, minor = tag.split(".")[:2]
    pin = re.search(r'"eclipse-zenoh>=(\d+)\.(\d+)[^,"]*,<(\d+)\.(\d+)"', (ROOT / "pyproject.toml").read_text())
    assert pin is not None, "pyproject.toml pins eclipse-zenoh to one minor version"
    assert (pin.group(1), pin.group(2)) == (major, minor)
    assert (int(pin.group(3)), int(pin.group(4))) == (int(major), int(minor) + 1)
    assert version("eclipse-zenoh").split(".")[:2] == [major, minor]


def test_the_sharded_profile_keeps_its_memory_in_postgres(compose: dict[str, Any]) -> None:
    """The shards share a PostgreSQL database, not a folder; its password is a secret file, as the token is."""
    services = compose["services"]
    db = services["postgres"]
    assert db["image"].startswith("postgres:") and "sharded" in db["profiles"]
    assert "pg_isready" in " ".join(db["healthcheck"]["test"])
    assert any(str(v).endswith(":/var/lib/postgresql/data") and str(v).split(":")[0] in compose["volumes"]
               for v in db["volumes"])  # fmt: skip
    assert db["environment"]["POSTGRES_PASSWORD_FILE"] == "/run/secrets/artgrid_db_password"
    shards = {name: svc for name, svc in _serving(compose).items() if "sharded" in svc.get("profiles", [])}
    assert len(shards) == 2
    for svc in shards.values():
        cmd = svc["command"]
        assert cmd[cmd.index("--store") + 1].startswith("postgresql://artgrid@postgres:5432/")
        assert cmd[cmd.index("--store-password-file") + 1] == "/run/secrets/artgrid_db_password"
        assert "artgrid_db_password" in svc["secrets"] and "volumes" not in svc
        assert svc["depends_on"]["postgres"]["condition"] == "service_healthy"


def _artgrid_commands(compose: dict[str, Any]) -> list[list[str]]:
    out = []
    for name, svc in compose["services"].items():
        if name in ("zenoh", "postgres"):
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
def test_docker_compose_config_is_valid(tmp_path: Path) -> None:
    """``docker-compose config`` accepts the file as written, and resolves the secret to the host's token file."""
    proc = subprocess.run(
        ["docker-compose", "-f", str(COMPOSE), "config"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    resolved = yaml.safe_load(proc.stdout)
    assert resolved["secrets"]["artgrid_token"]["file"] == str(ROOT / "docker" / "artgrid-token")
    assert resolved["services"]["artgrid"]["depends_on"]["zenoh"]["condition"] == "service_healthy"
    assert "/readyz" in " ".join(resolved["services"]["artgrid"]["healthcheck"]["test"])
    assert resolved["services"]["zenoh"]["healthcheck"]["test"]
