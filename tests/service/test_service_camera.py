"""A cell's camera over REST: calibration from markers, the empty-table image, doubtful objects refused."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
import numpy as np

from service.perception import Catalog, SceneObject, encode_image
from service.perception.tablecam import table_shot
from service.store import decode
from tests.service.conftest import Server, start_server

CAT = Catalog.default()


def _jpeg(img: np.ndarray) -> bytes:
    return encode_image(img, "jpeg", 92)


def _observe(c: httpx.Client, cell: str, mode: str, image: bytes) -> httpx.Response:
    return c.post("/observe", data={"cell": cell, "mode": mode}, files={"image": ("f.jpg", image, "image/jpeg")})


def _near(truth: list[SceneObject], seen: list[dict[str, Any]]) -> float:
    """Largest distance from a true object to the nearest seen object of its type."""
    return max(min(np.hypot(t.x - o["x"], t.y - o["y"]) for o in seen if o["type"] == t.type) for t in truth)


def test_calibration_is_stored_and_used_for_later_images(tmp_path: Path) -> None:
    shot = table_shot(7, tilted=True, count=4)
    server = start_server(tmp_path / "data")
    try:
        with server.client() as c:
            assert c.get("/cells/cam/camera").status_code == 404
            r = c.post("/cells/cam/calibration", content=_jpeg(shot.image), headers={"content-type": "image/jpeg"})
            assert r.status_code == 200, r.text
            info = r.json()
            assert info["calibrated"] and info["markers_found"] == [0, 1, 2, 3] and info["residual"] < 1.0
            r = _observe(c, "cam", "learn", _jpeg(shot.image))
            assert r.status_code == 200, r.text
            assert len(r.json()["objects"]) == 4 and _near(shot.objects, r.json()["objects"]) < 1.5
            # A layout without the markers in the image is refused by name, and changes nothing.
            r = c.post("/cells/cam/calibration?markers=4:0,0 5:200,0 6:200,200 7:0,200", content=_jpeg(shot.image))
            assert r.status_code == 422 and "missing ids: 4, 5, 6, 7" in r.json()["message"]
            assert c.get("/cells/cam/camera").json()["homography"] == info["homography"]
    finally:
        server.stop()
    server = start_server(tmp_path / "data")
    try:
        with server.client() as c:
            assert c.get("/cells/cam/camera").json()["homography"] == info["homography"]
            r = _observe(c, "cam", "recognize", _jpeg(shot.image))
            assert r.status_code == 200 and _near(shot.objects, r.json()["objects"]) < 1.5
            r = c.put("/cells/cam/camera", json={"clear_calibration": True})
            assert r.status_code == 200 and not r.json()["calibrated"]
            r = _observe(c, "cam", "recognize", _jpeg(shot.image))
            assert r.status_code != 200 or _near(shot.objects, r.json()["objects"]) > 5.0
    finally:
        server.stop()


def test_empty_table_image(server: Server) -> None:
    shot = table_shot(3, table="wood", count=3)
    empty = table_shot(3, table="wood", count=3, empty=True)
    with server.client() as c:
        r = c.post("/cells/wood/background", content=_jpeg(shot.image))
        assert r.status_code == 422 and "shows 3 object(s)" in r.json()["message"]
        r = c.post("/cells/wood/background", content=_jpeg(empty.image))
        assert r.status_code == 200 and r.json()["background"] and r.json()["background_size"] == [640, 480]
        r = _observe(c, "wood", "learn", _jpeg(shot.image))
        assert r.status_code == 200 and len(r.json()["objects"]) == 3 and _near(shot.objects, r.json()["objects"]) < 1
        small = table_shot(3, table="wood", count=3, width=320, height=240)
        r = _observe(c, "wood", "learn", _jpeg(small.image))
        assert r.status_code == 422 and "same camera" in r.json()["message"]
        assert c.post("/cells/wood/background", content=b"").status_code == 422


def _export_content(c: httpx.Client, cell: str) -> tuple[dict[str, Any], dict[str, Any]]:
    r = c.get(f"/cells/{cell}/export")
    assert r.status_code == 200
    snap = decode(r.content)
    extra = dict(snap.extra)
    extra.pop("exported_at")
    return {k: np.asarray(v).tolist() for k, v in snap.state.items()}, extra


def test_a_doubtful_object_is_refused_for_learning_and_marked_in_recognition(server: Server) -> None:
    mapping = CAT.to_mapping()
    mapping["types"][0]["colour"] = [228, 120, 40]  # an orange cube: between the red cube and the yellow prism
    odd = Catalog.from_mapping(mapping)
    scene = [SceneObject(100, 60, 60, 10), SceneObject(101, 140, 140, 30), SceneObject(102, 60, 150, 0)]
    ambiguous = table_shot(4, objects=scene, catalog=odd, table="grey", tilted=False)
    clear = table_shot(4, objects=scene, table="grey", tilted=False)
    with server.client() as c:
        assert _observe(c, "amb", "learn", _jpeg(clear.image)).status_code == 200
        before = _export_content(c, "amb")
        r = _observe(c, "amb", "learn", _jpeg(ambiguous.image))
        assert r.status_code == 422, r.text
        body = r.json()
        assert body["error"] == "ambiguous_scene" and "nothing was learned" in body["message"]
        assert len(body["detail"]) == 1
        d = body["detail"][0]
        assert abs(float(d["x"]) - 60) < 2 and abs(float(d["y"]) - 60) < 2 and float(d["confidence"]) < 0.5
        assert _export_content(c, "amb") == before
        r = _observe(c, "amb", "recognize", _jpeg(ambiguous.image))
        assert r.status_code == 200
        marks = sorted((round(o["x"]), o["doubtful"]) for o in r.json()["objects"])
        assert marks == [(60, False), (60, True), (140, False)]
        # A lower threshold lets the same image be learned.
        assert c.put("/cells/amb/camera", json={"min_confidence": 0.01}).json()["min_confidence"] == 0.01
        assert _observe(c, "amb", "learn", _jpeg(ambiguous.image)).status_code == 200
        assert c.put("/cells/amb/camera", json={"min_confidence": 2}).status_code == 422


def test_the_cli_calibrates_and_stores_the_empty_table(server: Server, tmp_path: Path) -> None:
    import subprocess
    import sys

    shot = table_shot(7, tilted=True, count=4)
    empty = table_shot(7, tilted=True, count=4, empty=True)
    marks, table = tmp_path / "markers.jpg", tmp_path / "empty.png"
    marks.write_bytes(_jpeg(shot.image))
    table.write_bytes(encode_image(empty.image, "png"))

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        cmd = [sys.executable, "-m", "client.cli", *args, "--url", server.url]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=120)

    r = run("calibrate", str(marks), "--cell", "cli-cam", "--dry-run")
    assert r.returncode == 0, r.stderr
    assert "calibrated from markers 0, 1, 2, 3" in r.stdout
    with server.client() as c:
        assert c.get("/cells/cli-cam/camera").status_code == 404  # a dry run stores (and creates) nothing
    r = run("calibrate", str(marks), "--cell", "cli-cam")
    assert r.returncode == 0 and "workspace corners in the image" in r.stdout, r.stderr
    r = run("background", str(table), "--cell", "cli-cam", "--json")
    assert r.returncode == 0, r.stderr
    assert '"background": true' in r.stdout
    r = run("calibrate", str(marks), "--cell", "cli-cam", "--markers", "0:1,1 1:2,2")
    assert r.returncode != 0 and "4 to" in r.stderr
    with server.client() as c:
        info = c.get("/cells/cli-cam/camera").json()
    assert info["calibrated"] and info["background"]


def test_demonstration_frames_go_through_the_calibration(server: Server) -> None:
    truth = table_shot(21, tilted=True, count=3).objects
    frames = [table_shot(21, tilted=True, objects=truth[: k + 1]) for k in range(len(truth))]
    assert all(np.allclose(f.calibration.homography, frames[0].calibration.homography) for f in frames)
    with server.client() as c:
        r = c.post("/cells/demo-cam/calibration", content=_jpeg(frames[-1].image))
        assert r.status_code == 200, r.text
        files = [("frames", (f"{i}.jpg", _jpeg(f.image), "image/jpeg")) for i, f in enumerate(frames)]
        r = c.post("/demonstrations", data={"cell": "demo-cam", "mode": "learn"}, files=files)
        assert r.status_code == 200, r.text
        seen = r.json()["objects"]
        assert len(seen) == 3 and _near(truth, seen) < 1.5
        # The assembly sequence is the order in which the frames added the blocks.
        steps = r.json()["assembly_sequence"]
        assert [st["type"] for st in steps] == [t.type for t in truth]
        assert max(np.hypot(st["x_obs"] - t.x, st["y_obs"] - t.y) for st, t in zip(steps, truth, strict=True)) < 2.0
