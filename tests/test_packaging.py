"""Packaging: the wheel builds with the declared build requirement and carries the MIT license the metadata names;
every runtime dependency is one the code imports."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
import zipfile
from email.parser import Parser
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PACKAGES = ("schemas", "service", "client", "robot_bridge")

#: distributions not imported under their own name (None: used by another library, not imported by name)
IMPORT_NAMES: dict[str, str | None] = {
    "fastapi-offline": "fastapi_offline",
    "pydantic-settings": "pydantic_settings",
    "python-multipart": None,  # FastAPI parses multipart forms with it
    "httptools": None,  # uvicorn parses HTTP with it (service.api.server takes its protocol)
    "opencv-python-headless": "cv2",
    "eclipse-zenoh": "zenoh",
    "prometheus-client": "prometheus_client",
    "pyyaml": "yaml",
}


def _sources() -> str:
    return "\n".join(p.read_text() for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def test_every_dependency_is_imported() -> None:
    names = [re.split(r"[<>=!~\[ ]", d, maxsplit=1)[0].lower() for d in PYPROJECT["project"]["dependencies"]]
    assert set(IMPORT_NAMES) <= set(names), set(IMPORT_NAMES) - set(names)
    code = _sources()
    for dist in names:
        module = IMPORT_NAMES.get(dist, dist.replace("-", "_"))
        if module is not None:
            assert re.search(rf"^\s*(import|from) {module}\b", code, flags=re.M), f"{dist} is never imported"
    assert "typer" not in (ROOT / "README.md").read_text()


def test_license_file_matches_the_metadata() -> None:
    assert PYPROJECT["project"]["license"] == "MIT"
    assert PYPROJECT["project"]["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "WITHOUT WARRANTY OF ANY KIND" in text
    (requirement,) = [r for r in PYPROJECT["build-system"]["requires"] if r.startswith("setuptools")]
    major = int(re.search(r">=(\d+)", requirement).group(1))  # type: ignore[union-attr]
    assert major >= 77, "setuptools reads an SPDX license expression from 77 on"


def test_the_wheel_builds_and_names_its_license(tmp_path: Path) -> None:
    """An isolated build, as pip does on a fresh clone: the build requirement must be enough for the metadata."""
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path), str(ROOT)],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    (wheel,) = tmp_path.glob("artgrid-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        meta = Parser().parsestr(z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode())
        assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names), names
    assert meta["License-Expression"] == "MIT"
    assert meta["License-File"] == "LICENSE"
    requires = " ".join(meta.get_all("Requires-Dist") or [])
    assert "typer" not in requires and "eclipse-zenoh" in requires
