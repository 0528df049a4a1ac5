"""Numbers arrive as numbers: no string-to-number or bool-to-number coercion at the boundary."""

from __future__ import annotations

from .conftest import Server, memory_of

CUBE = {"type": "cube", "x": 100.0, "y": 100.0}


def test_strings_and_bools_are_not_numbers(server: Server) -> None:
    with server.client() as c:
        assert c.post("/observe", json={"cell": "k", "objects": [CUBE], "sequence": [0]}).status_code == 200
        before = memory_of(c, "k")
        for name, change in (
            ("x as a string", {"x": "100"}),
            ("y as a bool", {"y": True}),
            ("rotation as a string", {"rotation": "0"}),
            ("scale as a bool", {"scale": True}),
            ("type id as a string", {"type": "100"}),
            ("type id as a bool", {"type": True}),
            ("type id as a float", {"type": 100.0}),
        ):
            r = c.post("/observe", json={"cell": "k", "objects": [{**CUBE, **change}]})
            assert r.status_code == 422 and r.json()["error"] == "bad_input", (name, r.text)
        for sequence in (["0"], [True], [0.0]):
            r = c.post("/observe", json={"cell": "k", "objects": [CUBE], "sequence": sequence})
            assert r.status_code == 422, (sequence, r.text)
        # Integers are numbers all the same.
        ok = c.post("/observe", json={"cell": "k", "mode": "recognize", "objects": [{**CUBE, "x": 100, "type": 100}]})
        assert ok.status_code == 200, ok.text
        assert memory_of(c, "k") == before


def test_configs_builds_and_camera_settings_take_numbers_and_flags_strictly(server: Server) -> None:
    with server.client() as c:
        assert c.post("/observe", json={"cell": "k", "objects": [CUBE], "sequence": [0]}).status_code == 200
        before = memory_of(c, "k")
        camera = c.get("/cells/k/camera").json()
        for config in (
            {"ga1": {"vigilance": "0.5"}},
            {"ga2": {"shadow_lmax": True}},
            {"ga2": {"shadow_k": True}},
            {"ga1": {"ras_weights": ["0.25", 0.25, 0.25, 0.25]}},
            {"ga1": {"d_max": "9"}},
            {"align_window": "3"},
            {"flat": 1},
            {"registration": 1},
        ):
            r = c.post("/cells/strict", json=config)
            assert r.status_code == 422 and r.json()["error"] == "bad_input", (config, r.text)
        assert c.get("/cells/strict").status_code == 404  # nothing was created
        for settings in ({"min_confidence": "0.5"}, {"clear_background": 1}, {"clear_calibration": "true"}):
            r = c.put("/cells/k/camera", json=settings)
            assert r.status_code == 422 and r.json()["error"] == "bad_input", (settings, r.text)
        assert c.get("/cells/k/camera").json() == camera
        build = {"objects": [CUBE], "parts": [{"type": "cube", "x": 20.0, "y": 180.0}], "publish": False}
        for change in ({"category": True, "objects": None}, {"publish": 0}, {"dry_run": "yes"},
                       {"origin": {"x": "100", "y": 100.0}}, {"origin": {"x": 100.0, "y": 100.0, "rotation": True}}):
            body = {k: v for k, v in {**build, **change}.items() if v is not None}
            r = c.post("/cells/k/build", json=body)
            assert r.status_code == 422 and r.json()["error"] == "bad_input", (change, r.text)
        # Real numbers and flags all the same.
        ok = c.post("/cells/strict", json={"ga1": {"vigilance": 1, "shadow_k": 2, "ras_weights": [1, 0, 0, 0]},
                                           "flat": False, "align_window": 2})
        assert ok.status_code in (200, 201), ok.text
        assert memory_of(c, "k") == before


def test_category_ids_in_paths_are_ascii_digits(server: Server) -> None:
    with server.client() as c:
        assert c.post("/observe", json={"cell": "k", "objects": [CUBE]}).status_code == 200
        tree = c.get("/cells/k/categories").json()
        before = memory_of(c, "k")
        good = c.get("/cells/k/categories/1")
        assert good.status_code in (200, 404), good.text  # an id, whether or not that category exists
        for raw in ("%2B1", "1_0", "%201", "1.0", "%C2%B2", "%D9%A3", "%EF%BC%91"):  # +1, ' 1', ², ٣, fullwidth 1
            for path in (f"/cells/k/categories/{raw}", f"/cells/k/categories/{raw}/prototype.png"):
                r = c.get(path)
                assert r.status_code == 422 and r.json()["error"] == "bad_input", (path, r.text)
                assert "category id" in r.json()["message"] or "integer" in r.json()["message"], (path, r.text)
        assert c.get("/cells/k/categories").json() == tree
        assert memory_of(c, "k") == before


def test_the_client_sends_numpy_numbers_as_numbers(server: Server) -> None:
    import numpy as np

    from client import ARTgridClient, InvalidInput

    with ARTgridClient(server.url, token="") as art:
        reply = art.learn([(np.int64(100), np.float32(100.0), np.float64(100.0), np.float32(0.0), np.float64(1.0)),
                           ("beam", np.int32(100), np.float32(120.5))], cell="np", sequence=np.array([1, 0]))
        assert [o.type for o in reply.objects] == [100, 101]
        assert reply.objects[1].x == 100.0 and reply.objects[1].y == 120.5
        again = art.recognize([{"type": np.uint16(100), "x": np.float16(100.0), "y": 100.0},
                               ("beam", 100, 120.5)], cell="np")
        assert again.ga2.category == reply.ga2.category
        art.create_cell("np-config", {"ga1": {"vigilance": np.float32(0.5)}, "align_window": np.int8(2)})
        # A numpy boolean is a boolean: refused where a number is due, before anything is sent.
        try:
            art.learn([(np.bool_(True), 100.0, 100.0)], cell="np")
        except InvalidInput as exc:
            assert exc.status == 0, exc
        else:
            raise AssertionError("a numpy boolean was taken for a type id")
