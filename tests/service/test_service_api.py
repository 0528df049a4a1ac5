"""End-to-end REST tests against a real ``artgrid serve`` process over loopback HTTP."""

from __future__ import annotations

import io
import zipfile

import cv2
import numpy as np

import schemas
from service.perception import encode_image, render_image


def _observe(client, cell, objects, mode="learn", sequence=None):  # type: ignore[no-untyped-def]
    body = {"cell": cell, "mode": mode, "objects": objects}
    if sequence is not None:
        body["sequence"] = sequence
    r = client.post("/observe", json=body)
    assert r.status_code == 200, r.text
    return schemas.ObserveReply.model_validate(r.json())


def test_learn_then_recognize_over_http(server, scenes) -> None:  # type: ignore[no-untyped-def]
    with server.client() as c:
        first = _observe(c, "cell-a", scenes["arch"], sequence=[0, 1, 2])
        assert first.cell_created and first.ga1.created and first.ga2.created
        assert first.observation_id is not None
        assert [o.name for o in first.objects] == ["cube", "cube", "beam"]
        # The arch's centroid is (100, 103.33): registration moves it to the grid centre.
        assert first.offset[0] == 0.0 and first.offset[1] != 0.0

        second = _observe(c, "cell-a", scenes["tower"])
        assert not second.cell_created
        assert second.ga2.category != first.ga2.category

        # The same arch elsewhere on the table: recognized as the first category.
        moved = [{**o, "x": o["x"] - 30, "y": o["y"] + 25} for o in scenes["arch"]]
        rec = _observe(c, "cell-a", moved, mode="recognize")
        assert rec.mode == "recognize" and rec.observation_id is None
        assert rec.recognized and rec.ga1.passed and rec.ga2.passed
        assert rec.ga2.category == first.ga2.category
        # The stored sequence comes back as steps; x_obs = x - offset puts it where the arch now stands.
        assert [s.mto_index for s in rec.assembly_sequence] == [0, 1, 2]
        step = rec.assembly_sequence[0]
        assert abs(step.x_obs - (80.0 - 30)) < 1.5 and abs(step.y_obs - (110.0 + 25)) < 1.5
        assert abs(step.x - step.x_obs - rec.offset[0]) < 1e-9

        info = c.get("/cells/cell-a").json()
        assert info["observations"] == 2 and info["ga2_categories"] == 2

        tree = schemas.CategoryTree.model_validate(c.get("/cells/cell-a/categories").json())
        assert tree.ga1_count >= 1 and tree.ga2_count == 2
        ga2_ids = {k.id for node in tree.tree for k in node.children}
        assert ga2_ids == {first.ga2.category, second.ga2.category}
        arch = next(k for node in tree.tree for k in node.children if k.id == first.ga2.category)
        assert len(arch.assembly_sequence) == 3 and arch.count == 1

        one = c.get(f"/cells/cell-a/categories/{first.ga2.category}")
        assert one.status_code == 200 and one.json()["level"] == 2
        assert c.get("/cells/cell-a/categories/999").status_code == 404

        png = c.get(f"/cells/cell-a/categories/{first.ga2.category}/prototype.png")
        assert png.headers["content-type"] == "image/png"
        img = cv2.imdecode(np.frombuffer(png.content, np.uint8), cv2.IMREAD_UNCHANGED)
        assert img.shape == (200, 200) and img.max() == 255


def test_image_and_object_list_land_in_the_same_categories(server, scenes) -> None:  # type: ignore[no-untyped-def]
    scene = [(o["type"], o["x"], o["y"], 0.0) for o in scenes["tower"]]
    png = encode_image(render_image(scene, 400, 400, seed=3))
    with server.client() as c:
        learned = _observe(c, "cam", scenes["tower"])
        r = c.post("/observe", data={"cell": "cam", "mode": "recognize"}, files={"image": ("f.png", png, "image/png")})
        assert r.status_code == 200, r.text
        rec = schemas.ObserveReply.model_validate(r.json())
        assert sorted(o.name for o in rec.objects) == ["cube", "cube", "cylinder", "prism"]
        assert rec.recognized and rec.ga2.category == learned.ga2.category

        # Learning from the image logs the detected objects.
        r = c.post("/observe", data={"cell": "cam"}, files={"image": ("f.png", png, "image/png")})
        assert r.status_code == 200 and r.json()["observation_id"] is not None
        assert c.get("/cells/cam").json()["observations"] == 2


def test_demonstration_sequence_is_the_order_of_appearance(server, scenes) -> None:  # type: ignore[no-untyped-def]
    tower = scenes["tower"]
    frames = [{"objects": tower[:k]} for k in range(1, len(tower) + 1)]
    with server.client() as c:
        r = c.post("/demonstrations", json={"cell": "demo", "frames": frames})
        assert r.status_code == 200, r.text
        rep = schemas.ObserveReply.model_validate(r.json())
        types = [s.type for s in rep.assembly_sequence]
        assert types == [102, 100, 100, 103]
        # Multipart frames (images) give the same order.
        pngs = [
            encode_image(render_image([(o["type"], o["x"], o["y"], 0.0) for o in tower[:k]], 400, 400, seed=k))
            for k in range(1, len(tower) + 1)
        ]
        files = [("frames", (f"{i}.png", p, "image/png")) for i, p in enumerate(pngs)]
        r = c.post("/demonstrations", data={"cell": "demo", "mode": "recognize"}, files=files)
        assert r.status_code == 200, r.text
        assert r.json()["recognized"] is True and r.json()["ga2"]["category"] == rep.ga2.category


def test_a_structure_missing_a_block_is_recognized_and_its_steps_land_on_the_blocks(server, scenes) -> None:  # type: ignore[no-untyped-def]
    tower = scenes["tower"]
    without_top = tower[:3]  # the prism on top is hidden: the centroid drops by about 10 units
    with server.client() as c:
        assert c.post("/cells/old-way", json={"registration": "centroid"}).status_code == 201
        for cell in ("new-way", "old-way"):
            _observe(c, cell, tower, sequence=[0, 1, 2, 3])
        assert not _observe(c, "old-way", without_top, mode="recognize").recognized
        rec = _observe(c, "new-way", without_top, mode="recognize")
        assert rec.recognized and len(rec.assembly_sequence) == 4
        for step, block in zip(rec.assembly_sequence, without_top, strict=False):
            assert abs(step.x_obs - block["x"]) < 1.5 and abs(step.y_obs - block["y"]) < 1.5
        top = rec.assembly_sequence[3]  # the hidden prism's step: where it stood in the full tower
        assert abs(top.x_obs - tower[3]["x"]) < 1.5 and abs(top.y_obs - tower[3]["y"]) < 1.5


def test_cell_lifecycle_export_import(server, scenes) -> None:  # type: ignore[no-untyped-def]
    with server.client() as c:
        r = c.post("/cells/line-1", json={"ga2": {"vigilance": 0.9}, "registration": True})
        assert r.status_code == 201 and r.json()["config"]["ga2"]["vigilance"] == 0.9
        assert r.json()["config"]["registration"] == "centroid"  # true: the centroid registration of old
        assert c.post("/cells/line-1", json={}).status_code == 409
        r = c.post("/cells/line-2")  # no body: defaults
        assert r.status_code == 201 and (r.json()["config"]["registration"], r.json()["config"]["align_window"]) == (
            "align", 12)
        r = c.post("/cells/line-3", json={"registration": "align", "align_window": 6})
        assert r.status_code == 201 and r.json()["config"]["align_window"] == 6
        assert c.delete("/cells/line-3").status_code == 204
        for bad in ({"align_window": 49}, {"registration": "middle"}, {"align_window": -1}, {"align_policy": 0},
                    {"align_policy": 999}):
            assert c.post("/cells/line-4", json=bad).status_code == 422, bad
        assert "align_policy 999 is not known" in c.post("/cells/line-4", json={"align_policy": 999}).text
        r = c.post("/cells/line-5", json={"align_policy": 1})
        assert r.status_code == 201 and r.json()["config"]["align_policy"] == 1
        assert c.delete("/cells/line-5").status_code == 204
        for name in ("arch", "tower", "row"):
            _observe(c, "line-1", scenes[name])
        before = c.get("/cells/line-1/categories").json()

        exp = c.get("/cells/line-1/export")
        assert exp.status_code == 200
        with zipfile.ZipFile(io.BytesIO(exp.content)) as zf:
            assert "__meta__.npy" in zf.namelist()
        with np.load(io.BytesIO(exp.content), allow_pickle=False) as npz:
            assert npz["__meta__"].dtype == np.uint8

        assert c.post("/cells/line-2/import", content=exp.content).status_code == 409
        r = c.post("/cells/line-2/import?replace=true", content=exp.content)
        assert r.status_code == 200 and r.json()["observations"] == 3
        assert r.json()["config"]["ga2"]["vigilance"] == 0.9
        after = c.get("/cells/line-2/categories").json()
        assert [n["category"]["id"] for n in after["tree"]] == [n["category"]["id"] for n in before["tree"]]
        assert after["ga2_count"] == before["ga2_count"]
        # The imported memory keeps learning exactly like the original.
        a = _observe(c, "line-1", scenes["arch"], mode="recognize")
        b = _observe(c, "line-2", scenes["arch"], mode="recognize")
        assert (a.ga2.category, a.ga2.score) == (b.ga2.category, b.ga2.score)

        r = c.post("/cells/line-1/reset")
        assert r.status_code == 200 and r.json()["ga2_categories"] == 0 and r.json()["observations"] == 0
        assert c.delete("/cells/line-1").status_code == 204
        assert c.get("/cells/line-1").status_code == 404
        assert c.get("/cells/line-1/categories").status_code == 404
        assert [x["name"] for x in c.get("/cells").json()] == ["line-2"]
        # A recognize for an unknown cell does not create it.
        r = c.post("/observe", json={"cell": "ghost", "mode": "recognize", "objects": scenes["arch"]})
        assert r.status_code == 404 and r.json()["error"] == "cell_not_found"
        assert c.get("/cells/ghost").status_code == 404


def test_health_ready_metrics(server, scenes) -> None:  # type: ignore[no-untyped-def]
    with server.client() as c:
        assert c.get("/healthz").json() == {"status": "ok"}
        assert c.get("/readyz").status_code == 200
        _observe(c, "m1", scenes["arch"])
        _observe(c, "m1", scenes["arch"], mode="recognize")
        c.get("/cells/m1/categories/12345")
        text = c.get("/metrics").text
        assert 'artgrid_observations_total{cell="m1",mode="learn"} 1.0' in text
        assert 'artgrid_observations_total{cell="m1",mode="recognize"} 1.0' in text
        assert 'artgrid_categories{cell="m1",level="2"} 1.0' in text
        assert 'route="/cells/{cell}/categories/{id}",status="404"' in text
        assert 'artgrid_http_request_duration_seconds_count{method="POST",route="/observe"} 2.0' in text
        doc = c.get("/openapi.json").json()
        assert "multipart/form-data" in doc["paths"]["/observe"]["post"]["requestBody"]["content"]
