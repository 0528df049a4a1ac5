"""Cells sharded over several ``artgrid serve`` processes behind one real Zenoh router on loopback."""

from __future__ import annotations

import json
import signal
import sqlite3
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import zenoh
from servers import Router

from service.bus.ownership import patterns_overlap
from service.perception import encode_image, render_image

SCENE = [
    {"type": "beam", "x": 100.0, "y": 110.0, "rotation": 0.0},
    {"type": "cube", "x": 90.0, "y": 90.0, "rotation": 0.0},
    {"type": "cube", "x": 110.0, "y": 90.0, "rotation": 0.0},
]


@pytest.fixture(scope="module")
def router() -> Iterator[Router]:
    r = Router()
    try:
        yield r
    finally:
        r.stop()


class Fleet:
    """The instances one test starts; all stopped at its end."""

    def __init__(self, kit: Any, router: Router, tmp: Path) -> None:
        self.kit, self.router, self.tmp = kit, router, tmp
        self.started: list[Any] = []

    def args(self, name: str, *cells: str) -> list[str]:
        out = ["--zenoh-mode", "client", "--zenoh-connect", self.router.endpoint, "--instance-name", name]
        for c in cells:
            out += ["--cells", c]
        return out

    def start(self, name: str, *cells: str, folder: str | None = None) -> Any:
        svc = self.kit.start_service(self._dir(folder or name), *self.args(name, *cells))
        self.started.append(svc)
        return svc

    def _dir(self, folder: str) -> Path:
        path = self.tmp / folder
        path.mkdir(exist_ok=True)
        return path

    def close(self) -> None:
        for svc in self.started:
            if svc.proc.poll() is None:
                svc.proc.kill()
                svc.proc.wait()


@pytest.fixture
def fleet(kit: Any, router: Router, tmp_path: Path) -> Iterator[Fleet]:
    f = Fleet(kit, router, tmp_path)
    try:
        yield f
    finally:
        f.close()


def learn(url: str, cell: str, dx: float = 0.0) -> httpx.Response:
    objects = [{**o, "x": float(o["x"]) + dx} for o in SCENE]  # type: ignore[arg-type]
    return httpx.post(f"{url}/observe", json={"cell": cell, "mode": "learn", "objects": objects}, timeout=60)


def owners(session: zenoh.Session) -> list[str]:
    return [str(r.ok.key_expr) for r in session.liveliness().get("artgrid/@owners/**", timeout=10) if r.ok]


def test_pattern_overlap() -> None:
    assert patterns_overlap("line1-*", "line1-a") and patterns_overlap("line1-a", "line1-*")
    assert patterns_overlap("*", "anything") and patterns_overlap("l*-a", "line*")
    assert not patterns_overlap("line1-*", "line2-*")
    assert not patterns_overlap("cell-?", "cell-10") and patterns_overlap("cell-?", "cell-[0-9]")
    assert not patterns_overlap("[!a]*", "a*")


def test_routing_forwarding_listing_and_watching(fleet: Fleet, kit: Any) -> None:
    a = fleet.start("inst-a", "line1-*")
    b = fleet.start("inst-b", "line2-*")
    seen: list[tuple[str, str]] = []
    watcher = kit.peer_session(fleet.router.endpoint)
    try:
        watcher.declare_subscriber(
            "artgrid/**", lambda s: seen.append((str(s.key_expr), s.payload.to_bytes().decode()))
        )
        # Puts on observe reach only the owner of each cell.
        pub = kit.peer_session(fleet.router.endpoint)
        try:
            for cell in ("line1-x", "line2-y"):
                pub.put(f"artgrid/{cell}/observe", json.dumps({"mode": "learn", "objects": SCENE}))
            kit.wait_for(lambda: sum(k.endswith("/result") for k, _ in seen) >= 2, 60, "both results")
        finally:
            pub.close()
        # Each instance's own store holds only its cells.
        for svc, mine, other in ((a, "line1-x", "line2-y"), (b, "line2-y", "line1-x")):
            assert svc.proc.poll() is None
            store = svc.data_dir / "artgrid.sqlite3"
            assert store.exists()
            with sqlite3.connect(store) as db:
                names = {r[0] for r in db.execute("select name from cells")}
            assert mine in names and other not in names, (svc.url, names)

        # REST on the non-owner answers with the owner's reply, and says who answered.
        r = learn(a.url, "line2-y", dx=3.0)
        assert r.status_code == 200, r.text
        assert r.headers["x-artgrid-served-by"] == "inst-b" and r.json()["served_by"] == "inst-b"
        direct = httpx.get(f"{b.url}/cells/line2-y/categories", timeout=30)
        forwarded = httpx.get(f"{a.url}/cells/line2-y/categories", timeout=30)
        assert forwarded.status_code == 200 and forwarded.headers["x-artgrid-served-by"] == "inst-b"
        assert forwarded.json() == direct.json()
        png = httpx.get(f"{a.url}/cells/line2-y/categories/0/prototype.png", timeout=30)
        assert png.status_code == 200 and png.headers["content-type"] == "image/png"
        assert png.content == httpx.get(f"{b.url}/cells/line2-y/categories/0/prototype.png", timeout=30).content
        missing = httpx.get(f"{a.url}/cells/line2-none", timeout=30)
        assert missing.status_code == 404 and missing.json()["error"] == "cell_not_found"
        assert missing.headers["x-artgrid-served-by"] == "inst-b"
        local = httpx.get(f"{a.url}/cells/line1-x", timeout=30)
        assert local.status_code == 200 and local.headers["x-artgrid-served-by"] == "inst-a"
        nobody = httpx.get(f"{a.url}/cells/line3-z/categories", timeout=30)
        assert nobody.status_code == 503 and nobody.json()["error"] == "no_owner"
        nobody = learn(a.url, "line3-z")
        assert nobody.status_code == 503 and nobody.json()["error"] == "no_owner"

        # GET /cells on any instance lists the whole deployment with owners.
        for svc in (a, b):
            cells = {c["name"]: c for c in httpx.get(f"{svc.url}/cells", timeout=30).json()}
            assert {n: c["owner"] for n, c in cells.items()} == {"line1-x": "inst-a", "line2-y": "inst-b"}
            assert cells["line2-y"]["observations"] == 2

        # One subscriber on the router sees the traffic of both instances, REST-forwarded learns included.
        results = [json.loads(p)["served_by"] for k, p in seen if k.endswith("/result")]
        assert {"inst-a", "inst-b"} <= set(results) and results.count("inst-b") == 2
        assert not any("@owners" in k for k, _ in seen)

        # Image uploads, demonstrations (JSON and multipart frames) and snapshots take the same one way.
        _forward_uploads(a.url, b.url)
    finally:
        watcher.close()


def _png(objects: list[dict[str, Any]]) -> bytes:
    return encode_image(render_image([(o["type"], o["x"], o["y"], o["rotation"]) for o in objects]))


def _forward_uploads(front: str, owner: str) -> None:
    served = "x-artgrid-served-by"
    up = httpx.post(
        f"{front}/observe", data={"cell": "line2-y", "mode": "recognize"},
        files={"image": ("scene.png", _png(SCENE), "image/png")}, timeout=60,
    )
    assert up.status_code == 200, up.text
    assert up.headers[served] == "inst-b" and up.json()["served_by"] == "inst-b" and up.json()["recognized"]
    frames = [{"objects": SCENE[: i + 1]} for i in range(len(SCENE))]
    demo = httpx.post(f"{front}/demonstrations", json={"cell": "line2-demo", "frames": frames}, timeout=60)
    assert demo.status_code == 200, demo.text
    assert demo.headers[served] == "inst-b" and demo.json()["cell_created"]
    assert [s["step"] for s in demo.json()["assembly_sequence"]] == [1, 2, 3]
    files = [("frames", (f"f{i}.png", _png(SCENE[: i + 1]), "image/png")) for i in range(len(SCENE))]
    multi = httpx.post(f"{front}/demonstrations", data={"cell": "line2-demo"}, files=files, timeout=60)
    assert multi.status_code == 200, multi.text
    assert multi.headers[served] == "inst-b" and multi.json()["ga2"]["category"] == demo.json()["ga2"]["category"]
    broken = [("frames", ("x.png", b"no", "image/png"))]
    bad = httpx.post(f"{front}/demonstrations", data={"cell": "line2-demo"}, files=broken, timeout=60)
    assert bad.status_code == 422 and bad.json()["error"] == "bad_input", bad.text
    nobody = httpx.post(f"{front}/demonstrations", json={"cell": "line9-x", "frames": frames}, timeout=60)
    assert nobody.status_code == 503 and nobody.json()["error"] == "no_owner"
    # A snapshot exported through the front instance imports into another cell of the owner.
    snapshot = httpx.get(f"{front}/cells/line2-demo/export", timeout=60)
    assert snapshot.status_code == 200 and snapshot.headers["x-artgrid-served-by"] == "inst-b"
    assert snapshot.headers["content-type"] == "application/vnd.artgrid.cell+npz"
    copied = httpx.post(f"{front}/cells/line2-copy/import", content=snapshot.content, timeout=60)
    assert copied.status_code == 200 and copied.headers[served] == "inst-b", copied.text
    again = httpx.post(f"{front}/cells/line2-copy/import", content=snapshot.content, timeout=60)
    assert again.status_code == 409 and again.json()["error"] == "cell_exists"
    def shape(cell: str) -> list[tuple[int, list[int]]]:
        tree = httpx.get(f"{owner}/cells/{cell}/categories").json()["tree"]
        return [(n["category"]["id"], [c["id"] for c in n["children"]]) for n in tree]

    assert shape("line2-copy") == shape("line2-demo") != []
    assert httpx.delete(f"{front}/cells/line2-copy", timeout=60).status_code == 204
    assert httpx.get(f"{owner}/cells/line2-copy").status_code == 404


def test_second_owner_is_refused(fleet: Fleet, kit: Any) -> None:
    fleet.start("first", "line1-*")
    dup = fleet.tmp / "dup"
    dup.mkdir()
    cmd = [
        sys.executable, "-m", "client.cli", "serve", "--port", str(kit.free_port()), "--data-dir", str(dup),
        "--log-level", "warning", *fleet.args("second", "line1-a"),
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert "'first'" in proc.stderr and "line1-*" in proc.stderr and "line1-a" in proc.stderr
    assert "Traceback" not in proc.stderr  # one clear line for the operator, not a failed start-up
    watcher = kit.peer_session(fleet.router.endpoint)
    try:
        keys = owners(watcher)
    finally:
        watcher.close()
    assert [k for k in keys if "second" in k] == [] and any("first" in k for k in keys)


def test_hand_over_after_sigkill_loses_no_acknowledged_observation(fleet: Fleet, kit: Any) -> None:
    front = fleet.start("front", "front-*")
    owner = fleet.start("owner-1", "line7-*", folder="shared")
    acked: list[int] = []
    failed: list[int] = []
    stop = threading.Event()

    def send() -> None:
        i = 0
        while not stop.is_set():
            i += 1
            try:
                r = learn(front.url, "line7-a", dx=float(i % 40))
            except httpx.HTTPError:
                failed.append(i)
                continue
            if r.status_code == 200:
                acked.append(int(r.json()["observation_id"]))
            else:
                assert r.status_code == 503, r.text
                failed.append(i)

    sender = threading.Thread(target=send)
    sender.start()
    try:
        kit.wait_for(lambda: len(acked) >= 10, 120, "ten acknowledged learns")
        owner.proc.send_signal(signal.SIGKILL)
        owner.proc.wait(30)
        at_kill = len(acked)
        watcher = kit.peer_session(fleet.router.endpoint)
        try:
            kit.wait_for(lambda: not any("owner-1" in k for k in owners(watcher)), 60, "the owner's tokens to go")
        finally:
            watcher.close()
        kit.wait_for(lambda: len(failed) >= 1, 60, "a request refused while nobody owns the cell")
        fleet.start("owner-2", "line7-*", folder="shared")
        kit.wait_for(lambda: len(acked) >= at_kill + 5, 120, "learns acknowledged by the replacement")
    finally:
        stop.set()
        sender.join(120)
    info = httpx.get(f"{front.url}/cells/line7-a", timeout=30)
    assert info.headers["x-artgrid-served-by"] == "owner-2"
    # Every acknowledged observation is in the log the replacement serves; at most one unacknowledged one (in
    # flight at the kill) may have been committed too.
    with sqlite3.connect(owner.data_dir / "artgrid.sqlite3") as db:
        ids = {r[0] for r in db.execute("select id from observations where cell = 'line7-a'")}
    assert len(set(acked)) == len(acked) and set(acked) <= ids
    assert info.json()["observations"] == len(ids) and len(ids) <= len(acked) + 1
