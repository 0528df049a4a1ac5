"""``artgrid watch`` and the README's Python subscriber against a real service on Zenoh.

Each watcher runs as a subprocess; samples are put until the watcher has shown one (a new subscriber is known to
the service's peer only after a moment), then the samples the test is about are sent and looked for.
"""

from __future__ import annotations

import json
import queue
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

import httpx
import zenoh

from client.watch import Seen, summarise
from service.perception.camera import render_image
from service.perception.imageio import encode_image

if TYPE_CHECKING:
    from tests.bus.conftest import Kit, Service

ROOT = Path(__file__).resolve().parents[2]


class Lines:
    """The stdout lines of a subprocess, read on a thread."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc, self.lines, self._q = proc, list[str](), queue.Queue[str]()
        assert proc.stdout is not None
        out = proc.stdout
        threading.Thread(target=lambda: [self._q.put(line) for line in out], daemon=True).start()

    def wait(self, predicate: Callable[[str], bool], timeout: float, poke: Callable[[], None] | None = None) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if poke is not None:
                poke()
            try:
                line = self._q.get(timeout=0.3)
            except queue.Empty:
                if self.proc.poll() is not None and self._q.empty():
                    break
                continue
            self.lines.append(line.rstrip("\n"))
            if predicate(self.lines[-1]):
                return self.lines[-1]
        raise AssertionError(f"no such line within {timeout} s; got:\n" + "\n".join(self.lines))


@contextmanager
def spawn(argv: list[str]) -> Iterator[Lines]:
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        yield Lines(proc)
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(10)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


def _watch(service: Service, *args: str) -> list[str]:
    return [sys.executable, "-m", "client.cli", "watch", "--connect", service.endpoint, *args]


def _png() -> bytes:
    return encode_image(render_image([("beam", 100, 110, 0), ("cube", 90, 90, 0), ("cube", 110, 90, 0)]))


def _recognize(service: Service, cell: str, kit: Kit) -> Callable[[], None]:
    def poke() -> None:
        httpx.post(f"{service.url}/observe", json={"cell": cell, "mode": "recognize", "objects": kit.SCENE})

    return poke


def test_watch_prints_json_images_and_results(service: Service, raw: zenoh.Session, kit: Kit) -> None:
    cell = "watch-lines"
    httpx.post(f"{service.url}/observe", json={"cell": cell, "mode": "learn", "objects": kit.SCENE}).raise_for_status()
    with spawn(_watch(service, f"artgrid/{cell}/**", "--duration", "60")) as out:
        out.wait(lambda line: f"artgrid/{cell}/result" in line, 30, poke=_recognize(service, cell, kit))
        png = _png()
        raw.put(
            f"artgrid/{cell}/observe",
            png,
            encoding=zenoh.Encoding.IMAGE_PNG,
            attachment="mode=recognize",
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        image_line = out.wait(lambda line: f"artgrid/{cell}/observe" in line, 30)
        assert image_line.endswith(f"<image/png {len(png)} bytes>")
        # the service's limit in this module is 64 KiB: the refusal is published too
        assert any(f"artgrid/{cell}/error error=payload_too_large" in line for line in out.lines) or out.wait(
            lambda line: f"artgrid/{cell}/error error=payload_too_large" in line, 30
        )
        result = next(line for line in out.lines if f"artgrid/{cell}/result" in line)
        assert f"cell={cell}" in result and "mode=recognize" in result and "ga2=#1" in result
        raw.put(f"artgrid/{cell}/build", b'{"cell": "x"')
        assert out.wait(lambda line: f"artgrid/{cell}/build" in line, 30).endswith('{"cell": "x"')
        assert re.match(r"^\d\d:\d\d:\d\d\.\d{3} artgrid/", image_line)


def test_watch_json_and_count(service: Service, raw: zenoh.Session, kit: Kit) -> None:
    cell = "watch-json"
    httpx.post(f"{service.url}/observe", json={"cell": cell, "mode": "learn", "objects": kit.SCENE}).raise_for_status()
    with spawn(_watch(service, f"artgrid/{cell}/result", "--json", "--count", "2", "--duration", "60")) as out:
        first = json.loads(out.wait(lambda line: True, 30, poke=_recognize(service, cell, kit)))
        assert first["key"] == f"artgrid/{cell}/result" and first["kind"] == "put"
        assert first["payload"]["cell"] == cell and first["payload"]["mode"] == "recognize"
        assert first["bytes"] > 100 and first["time"].endswith("+00:00")
        out.wait(lambda line: True, 30, poke=_recognize(service, cell, kit))
        assert out.proc.wait(15) == 0  # --count 2: it stops by itself


def test_watch_refuses_bad_usage_and_unreachable_endpoints(kit: Kit) -> None:
    bad = subprocess.run([sys.executable, "-m", "client.cli", "watch", "artgrid//x"], capture_output=True, text=True)
    assert bad.returncode == 2 and "not a key expression" in bad.stderr
    port = kit.free_port()
    gone = subprocess.run(
        [sys.executable, "-m", "client.cli", "watch", "--connect", f"tcp/127.0.0.1:{port}", "--duration", "1"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert gone.returncode == 3 and "cannot open a Zenoh session" in gone.stderr


def test_summaries() -> None:
    def seen(payload: bytes, encoding: str = "application/json") -> Seen:
        return Seen(0.0, "artgrid/c/x", "put", encoding, None, payload)

    assert summarise(seen(b"\x89PNG\r\n\x1a\n" + bytes(100), "zenoh/bytes")) == "<image/png 108 bytes>"
    assert summarise(seen(b"\xff\xd8\xff\xe0" + bytes(6), "image/jpeg")) == "<image/jpeg 10 bytes>"
    assert summarise(seen(bytes([0xFE, 0xFF, 0x00]), "zenoh/bytes")) == "<3 bytes>"
    event = b'{"order_id": "b-1", "cell": "c", "kind": "step_done", "step": 2, "of": 3, "message": ""}'
    assert summarise(seen(event)) == "order_id=b-1 cell=c kind=step_done step=2 of=3"
    reply = b'{"cell": "c", "mode": "learn", "ga1": {"category": 0}, "ga2": {"category": null}, "objects": [1, 2]}'
    assert summarise(seen(reply)) == "cell=c mode=learn ga1=#0 ga2=- objects=[2]"
    assert len(summarise(seen(json.dumps({"message": "x" * 500}).encode()))) <= 160


def test_readme_subscriber_survives_image_payloads(service: Service, raw: zenoh.Session) -> None:
    readme = (ROOT / "README.md").read_text()
    assert "zenoh subscribe" not in readme  # no such command comes with the package
    block = next(b for b in re.findall(r"```python\n(.*?)```", readme, re.S) if 'declare_subscriber("artgrid/**"' in b)
    code = block.replace("tcp/127.0.0.1:7447", service.endpoint)
    png = _png()
    with spawn([sys.executable, "-c", code]) as out:
        line = out.wait(
            lambda line: "image/png" in line,
            30,
            poke=lambda: raw.put("artgrid/readme-sub/observe", png, encoding=zenoh.Encoding.IMAGE_PNG),
        )
        assert line == f"artgrid/readme-sub/observe <image/png {len(png)} bytes>"
        assert out.proc.wait(30) == 0, out.proc.stderr.read() if out.proc.stderr else ""
