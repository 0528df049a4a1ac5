"""Every example block of the README runs, in order, against a real service (REST and Zenoh on free ports).

Blocks marked ``<!-- not run ... -->`` (set-up commands, long-running servers, Docker) are skipped. The README's
default addresses are rewritten to this test's server, so the text stays what a user types.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from servers import ServiceProcess, free_port

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"(<!-- not run[^>]*-->\n)?```(sh|python)\n(.*?)```", re.S)


def _blocks() -> list[tuple[str, str]]:
    text = (ROOT / "README.md").read_text()
    return [(lang, code) for skip, lang, code in BLOCK.findall(text) if not skip]


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServiceProcess]:
    root = tmp_path_factory.mktemp("readme-server")
    with ServiceProcess(data_dir=root / "data", log=root / "serve.log", zenoh_port=free_port()).running() as srv:
        yield srv


def test_the_readme_has_runnable_examples() -> None:
    langs = [lang for lang, _ in _blocks()]
    assert langs.count("python") >= 4 and langs.count("sh") >= 3


def test_readme_examples_run(service: ServiceProcess, tmp_path: Path) -> None:
    arm_port = str(free_port())
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["ARTGRID_URL"] = service.url
    env.pop("ARTGRID_API_TOKEN", None)
    for number, (lang, code) in enumerate(_blocks()):
        code = code.replace("http://127.0.0.1:8000", service.url).replace("localhost:8000", service.url)
        code = code.replace("tcp/127.0.0.1:7447", service.zenoh_endpoint).replace("7460", arm_port)
        argv = ["bash", "-euo", "pipefail", "-c", code] if lang == "sh" else [sys.executable, "-c", code]
        proc = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
        where = f"README block {number} ({lang}):\n{code}\n--- stdout\n{proc.stdout[-3000:]}\n--- stderr\n"
        assert proc.returncode == 0, where + proc.stderr[-3000:]
        assert '"error":' not in proc.stdout, where + proc.stderr[-3000:]
