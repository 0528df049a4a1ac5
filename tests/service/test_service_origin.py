"""Pages of other sites cannot change memory through the operator's browser, nor read it by DNS rebinding."""

from __future__ import annotations

import io

from .conftest import SCENES, Spawner, memory_of

EVIL = "http://evil.example"


def test_cross_site_requests_and_foreign_hosts_are_refused(spawn: Spawner) -> None:
    s = spawn("--allowed-origin", "http://dashboard.example:9000")
    own = f"http://127.0.0.1:{s.port}"
    with s.client() as c:
        assert c.post("/observe", json={"cell": "victim", "objects": SCENES["arch"]}).status_code == 200
        export = c.get("/cells/victim/export").content
        before = memory_of(c, "victim")
        # What a page on another site can make a browser send without a preflight ("simple" requests).
        attacks = [
            ("reset, no body", "POST", "/cells/victim/reset", {}),
            ("delete", "DELETE", "/cells/victim", {}),
            ("multipart learn", "POST", "/observe", {
                "data": {"cell": "victim", "mode": "learn"},
                "files": {"image": ("a.png", io.BytesIO(b"\x89PNG not really"), "image/png")},
            }),
            ("text/plain import", "POST", "/cells/victim/import?replace=true", {
                "content": export, "headers": {"content-type": "text/plain"},
            }),
        ]
        for name, method, path, kw in attacks:
            headers = {**kw.pop("headers", {}), "origin": EVIL}
            r = c.request(method, path, headers=headers, **kw)
            assert r.status_code == 403 and r.json()["error"] == "origin_refused", (name, r.status_code, r.text)
            assert "evil.example" in r.json()["message"]
        for headers in ({"origin": "null"}, {"sec-fetch-site": "cross-site"}, {"sec-fetch-site": "same-site"}):
            r = c.post("/cells/victim/reset", headers=headers)
            assert r.status_code == 403 and r.json()["error"] == "origin_refused", (headers, r.text)
        # DNS rebinding: the attacker's own name pointed at 127.0.0.1; reads are refused too.
        for path in ("/cells/victim/export", "/cells", "/"):
            r = c.get(path, headers={"host": "evil.example"})
            assert r.status_code == 421 and r.json()["error"] == "host_refused", (path, r.text)
        assert memory_of(c, "victim") == before

        # The service's own pages, listed origins and programs (no Origin at all) still work.
        assert c.get("/cells", headers={"host": f"localhost:{s.port}"}).status_code == 200
        ok = {"cell": "victim", "mode": "recognize", "objects": SCENES["arch"]}
        assert c.post("/observe", json=ok, headers={"origin": own}).status_code == 200
        assert c.post("/observe", json=ok, headers={"origin": "http://dashboard.example:9000"}).status_code == 200
        assert c.post("/observe", json=ok, headers={"sec-fetch-site": "same-origin"}).status_code == 200
        assert c.post("/cells/victim/reset").status_code == 200


def test_allowed_hosts_add_names(spawn: Spawner) -> None:
    s = spawn("--allowed-host", "artgrid.lab")
    with s.client() as c:
        assert c.get("/cells", headers={"host": "artgrid.lab:8000"}).status_code == 200
        assert c.get("/cells", headers={"host": "127.0.0.1"}).status_code == 200
        assert c.get("/cells", headers={"host": "other.lab"}).status_code == 421
