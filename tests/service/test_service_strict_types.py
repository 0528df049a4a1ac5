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
