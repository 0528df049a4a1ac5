"""New cells are capped in number and in rate per client: learning into fresh names cannot grow memory forever."""

from __future__ import annotations

import httpx

from .conftest import SCENES, Spawner


def _client(url: str, address: str) -> httpx.Client:
    """A client whose connections come from ``address`` (any 127/8 address is this host)."""
    return httpx.Client(base_url=url, transport=httpx.HTTPTransport(local_address=address), timeout=30)


def test_cells_are_capped_in_number_and_in_rate(spawn: Spawner) -> None:
    s = spawn("--max-cells", "5", "--cell-creations-per-minute", "3")
    learn = {"objects": SCENES["arch"]}
    with _client(s.url, "127.0.0.1") as a, _client(s.url, "127.0.0.2") as b, _client(s.url, "127.0.0.4") as c:
        for i in range(3):
            assert a.post("/observe", json={**learn, "cell": f"a{i}"}).status_code == 200
        r = a.post("/observe", json={**learn, "cell": "a3"})
        assert r.status_code == 429 and r.json()["error"] == "rate_limited", r.text
        assert "--cell-creations-per-minute" in r.json()["message"]
        assert a.post("/cells/a4").status_code == 429
        # Learning into a cell that exists is not a creation.
        assert a.post("/observe", json={**learn, "cell": "a0"}).status_code == 200
        # Another client has its own allowance, until the instance holds --max-cells.
        assert b.post("/observe", json={**learn, "cell": "b0"}).status_code == 200
        assert b.post("/cells/b1").status_code == 201
        export = b.get("/cells/b0/export").content
        for refused in (
            c.post("/observe", json={**learn, "cell": "c0"}),
            c.post("/cells/c1"),
            c.post("/cells/c2/import", content=export),
        ):
            assert refused.status_code == 409 and refused.json()["error"] == "cell_limit", refused.text
            assert "--max-cells" in refused.json()["message"]
        assert sorted(x["name"] for x in c.get("/cells").json()) == ["a0", "a1", "a2", "b0", "b1"]
        assert c.get("/cells/a0").json()["observations"] == 2
        # Deleting one makes room again.
        assert b.delete("/cells/b1").status_code == 204
        assert c.post("/cells/c1").status_code == 201
