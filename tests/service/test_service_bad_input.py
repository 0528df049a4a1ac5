"""Every kind of bad input gets a 4xx ErrorReply naming the problem, never a 5xx, and never changes memory."""

from __future__ import annotations

import base64
import io
import json
import re
from typing import Any

import numpy as np
import pytest

import schemas

ARCH = [
    {"type": "cube", "x": 80.0, "y": 110.0},
    {"type": "cube", "x": 120.0, "y": 110.0},
    {"type": "beam", "x": 100.0, "y": 90.0},
]
LIMIT = 200_000


def _obs(**kw: Any) -> dict[str, Any]:
    return {"cell": "c", "mode": "learn", "objects": ARCH, **kw}


def _npz(**arrays: Any) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def _pickled_npz() -> bytes:
    buf = io.BytesIO()
    np.savez(buf, __meta__=np.array([{"format": "artgrid-state"}], dtype=object))
    return buf.getvalue()


JSON = {"content-type": "application/json"}

# (id, method, path, request kwargs, expected status, expected error code, regex the message must match)
CASES: list[tuple[str, str, str, dict[str, Any], int, str, str]] = [
    ("malformed-json", "POST", "/observe", {"content": b'{"cell": "c", ', "headers": JSON}, 422, "bad_input",
     "(?i)json"),
    ("not-an-object", "POST", "/observe", {"json": [1, 2, 3]}, 422, "bad_input", "(?i)object|dictionary|model"),
    ("wrong-type", "POST", "/observe", {"json": _obs(objects=[{"type": "cube", "x": "left", "y": 1}])}, 422,
     "bad_input", r"objects\.0\.x"),
    ("nan", "POST", "/observe", {"content": b'{"objects": [{"type": "cube", "x": NaN, "y": 1}]}', "headers": JSON},
     422, "bad_input", r"objects\.0\.x"),
    ("infinity", "POST", "/observe",
     {"content": b'{"objects": [{"type": "cube", "x": 1, "y": Infinity}]}', "headers": JSON}, 422, "bad_input",
     r"objects\.0\.y"),
    ("huge-coordinate", "POST", "/observe", {"json": _obs(objects=[{"type": "cube", "x": 1e12, "y": 1}])}, 422,
     "bad_input", r"objects\.0\.x"),
    ("huge-rotation", "POST", "/observe",
     {"json": _obs(objects=[{"type": "cube", "x": 1, "y": 1, "rotation": 1e9}])}, 422, "bad_input", "rotation"),
    ("zero-scale", "POST", "/observe", {"json": _obs(objects=[{"type": "cube", "x": 1, "y": 1, "scale": 0}])},
     422, "bad_input", "scale"),
    ("unknown-type-name", "POST", "/observe", {"json": _obs(objects=[{"type": "cone", "x": 90, "y": 90}])}, 422,
     "bad_input", "cone"),
    ("unknown-type-id", "POST", "/observe", {"json": _obs(objects=[{"type": 999, "x": 90, "y": 90}])}, 422,
     "bad_input", "999"),
    ("too-many-objects", "POST", "/observe",
     {"json": _obs(objects=[{"type": "cube", "x": 10 + i % 10, "y": 10} for i in range(257)])}, 422, "bad_input",
     "objects"),
    ("empty-scene", "POST", "/observe", {"json": _obs(objects=[])}, 422, "bad_input", "no objects"),
    ("off-the-grid", "POST", "/observe", {"json": _obs(objects=[{"type": "cube", "x": 9000, "y": 9000}])}, 422,
     "bad_input", "activity"),
    ("bad-cell-name", "POST", "/observe", {"json": _obs(cell="../etc/passwd")}, 422, "bad_input", "cell"),
    ("bad-mode", "POST", "/observe", {"json": _obs(mode="teach")}, 422, "bad_input", "mode"),
    ("unknown-field", "POST", "/observe", {"json": _obs(colour="red")}, 422, "bad_input", "colour"),
    ("sequence-missing-object", "POST", "/observe", {"json": _obs(sequence=[0, 5])}, 422, "bad_input",
     "missing objects"),
    ("sequence-repeats", "POST", "/observe", {"json": _obs(sequence=[0, 0])}, 422, "bad_input", "more than once"),
    ("sequence-with-image", "POST", "/observe",
     {"json": {"cell": "c", "image": {"data": "aGVsbG8="}, "sequence": [0]}}, 422, "bad_input", "sequence"),
    ("objects-and-image", "POST", "/observe", {"json": _obs(image={"data": "aGVsbG8="})}, 422, "bad_input",
     "exactly one"),
    ("neither-objects-nor-image", "POST", "/observe", {"json": {"cell": "c"}}, 422, "bad_input", "exactly one"),
    ("image-not-an-image", "POST", "/observe",
     {"json": {"cell": "c", "image": {"data": base64.b64encode(b"GIF89a not really").decode()}}}, 422,
     "bad_input", "(?i)image"),
    ("image-not-base64", "POST", "/observe", {"json": {"cell": "c", "image": {"data": "abc"}}}, 422, "bad_input",
     "(?i)base64"),
    ("truncated-png", "POST", "/observe",
     {"files": {"image": ("x.png", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", "image/png")}, "data": {"cell": "c"}},
     422, "bad_input", "(?i)image|png"),
    ("multipart-without-image", "POST", "/observe", {"files": {"other": ("x", b"1")}, "data": {"cell": "c"}}, 422,
     "bad_input", "image"),
    ("multipart-image-as-text", "POST", "/observe",
     {"data": {"cell": "c", "image": "hello"}, "files": {"f": ("a", b"")}}, 422, "bad_input", "image"),
    ("wrong-content-type", "POST", "/observe", {"content": b"cell=c", "headers": {"content-type": "text/plain"}},
     422, "bad_input", "content type"),
    ("oversized-body", "POST", "/observe", {"content": b"x" * (LIMIT + 10), "headers": JSON}, 413,
     "payload_too_large", "limit"),
    ("oversized-chunked-body", "POST", "/observe",
     {"content": iter([b"x" * 50_000] * 6), "headers": JSON}, 413, "payload_too_large", "limit"),
    ("demo-no-frames", "POST", "/demonstrations", {"json": {"cell": "c", "frames": []}}, 422, "bad_input",
     "frames"),
    ("demo-unknown-type", "POST", "/demonstrations",
     {"json": {"cell": "c", "frames": [{"objects": [{"type": "cone", "x": 1, "y": 1}]}]}}, 422, "bad_input",
     "cone"),
    ("demo-multipart-no-frames", "POST", "/demonstrations", {"data": {"cell": "c"}, "files": {"x": ("a", b"1")}},
     422, "bad_input", "frames"),
    ("demo-ends-empty", "POST", "/demonstrations", {"json": {"cell": "c", "frames": [{"objects": []}]}}, 422,
     "bad_input", "(?i)no (block|object)"),
    ("deep-nesting-config", "POST", "/cells/deep",
     {"content": b'{"ga2": ' + b"[" * 40_000 + b"]" * 40_000 + b"}", "headers": JSON}, 422, "bad_input",
     "(?i)nested too deeply"),
    ("deep-nesting-build", "POST", "/cells/c/build",
     {"content": b'{"a": ' * 20_000 + b"1" + b"}" * 20_000, "headers": JSON}, 422, "bad_input",
     "(?i)nested too deeply"),
    ("deep-nesting-camera", "PUT", "/cells/c/camera",
     {"content": b"[" * 40_000 + b"]" * 40_000, "headers": JSON}, 422, "bad_input", "(?i)nested too deeply"),
    ("bad-cell-in-path", "GET", "/cells/-bad-", {}, 422, "bad_input", "cell"),
    ("too-long-cell-in-path", "POST", "/cells/" + "a" * 65, {"json": {}}, 422, "bad_input", "cell"),
    ("category-id-negative", "GET", "/cells/c/categories/-1", {}, 422, "bad_input", "id"),
    ("category-id-text", "GET", "/cells/c/categories/abc", {}, 422, "bad_input", "id"),
    ("category-id-huge", "GET", "/cells/c/categories/99999999999", {}, 422, "bad_input", "id"),
    ("unknown-category", "GET", "/cells/c/categories/4242", {}, 404, "category_not_found", "4242"),
    ("config-bad-ramp", "POST", "/cells/new", {"json": {"ga1": {"d_min": 20, "d_max": 10}}}, 422, "bad_input",
     "d_min"),
    ("config-bad-vigilance", "POST", "/cells/new", {"json": {"ga2": {"vigilance": 2}}}, 422, "bad_input",
     "vigilance"),
    ("config-unknown-key", "POST", "/cells/new", {"json": {"ga3": {}}}, 422, "bad_input", "ga3"),
    ("config-ras-weights", "POST", "/cells/new", {"json": {"ga2": {"ras_weights": [1, 1, 1, 1]}}}, 422,
     "bad_input", "ras_weights"),
    ("create-existing", "POST", "/cells/c", {"json": {}}, 409, "cell_exists", "exists"),
    ("import-junk", "POST", "/cells/c/import?replace=true", {"content": b"not a zip"}, 422, "bad_input",
     "npz"),
    ("import-empty", "POST", "/cells/c/import?replace=true", {"content": b""}, 422, "bad_input", "empty"),
    ("import-pickle", "POST", "/cells/c/import?replace=true", {"content": _pickled_npz()}, 422, "bad_input",
     "(?i)pickle|unreadable"),
    ("import-no-meta", "POST", "/cells/c/import?replace=true", {"content": _npz(a=np.zeros(3))}, 422, "bad_input",
     "__meta__"),
    ("import-bad-replace", "POST", "/cells/c/import?replace=maybe", {"content": b"x"}, 422, "bad_input",
     "replace"),
    ("unknown-route", "GET", "/nothing-here", {}, 404, "not_found", "(?i)not found"),
    ("wrong-method", "PUT", "/observe", {}, 405, "method_not_allowed", "(?i)method"),
]


def _tampered_exports(export: bytes) -> list[tuple[str, bytes, str]]:
    """Valid archives whose content is inconsistent: each must be refused before anything changes."""
    with np.load(io.BytesIO(export), allow_pickle=False) as npz:
        members = {k: npz[k] for k in npz.files}
    meta = json.loads(members["__meta__"].tobytes())

    def pack(m: dict[str, Any], arrays: dict[str, Any]) -> bytes:
        out = dict(arrays)
        out["__meta__"] = np.frombuffer(json.dumps(m).encode(), np.uint8)
        return _npz(**out)

    arrays = {k: v for k, v in members.items() if k != "__meta__"}
    cases = []
    m = json.loads(json.dumps(meta))
    m["version"] = 99
    cases.append(("future-version", pack(m, arrays), "version"))
    m = json.loads(json.dumps(meta))
    m["log"] = m["log"][:-1]
    cases.append(("log-shorter-than-memory", pack(m, arrays), "log"))
    m = json.loads(json.dumps(meta))
    m["log"][0]["objects"][0][0] = 777
    cases.append(("log-unknown-type", pack(m, arrays), "777"))
    weights_key = next(k for k, v in m["arrays"].items() if v == "ga2.weights")
    bad = dict(arrays)
    bad[weights_key] = arrays[weights_key][:, :10, :10]
    cases.append(("weights-wrong-shape", pack(meta, bad), "(?i)shape|weights"))
    return cases


@pytest.fixture
def small_server(spawn):  # type: ignore[no-untyped-def]
    return spawn("--max-body-bytes", str(LIMIT))


def _snapshot(c) -> tuple[Any, ...]:  # type: ignore[no-untyped-def]
    cells = c.get("/cells").json()
    trees = {x["name"]: c.get(f"/cells/{x['name']}/categories").json() for x in cells}
    return json.dumps(cells, sort_keys=True), json.dumps(trees, sort_keys=True)


def test_bad_input_is_refused_cleanly_and_changes_nothing(small_server) -> None:  # type: ignore[no-untyped-def]
    with small_server.client() as c:
        for _ in range(2):
            assert c.post("/observe", json=_obs()).status_code == 200
        assert c.post("/observe", json=_obs(objects=ARCH[:2])).status_code == 200
        export = c.get("/cells/c/export").content
        before = _snapshot(c)
        failures = []
        for name, method, path, kwargs, status, code, pattern in CASES:
            r = c.request(method, path, **kwargs)
            try:
                body = schemas.ErrorReply.model_validate(r.json())
                ok = r.status_code == status and body.error == code and re.search(pattern, body.message)
                assert "Traceback" not in body.message
            except Exception as exc:  # collect every failing case, then report them together
                failures.append(f"{name}: {r.status_code} {r.text[:300]} ({exc})")
                continue
            if not ok:
                failures.append(f"{name}: expected {status} {code} /{pattern}/, got {r.status_code} {r.text[:300]}")
        for name, data, pattern in _tampered_exports(export):
            r = c.post("/cells/c/import?replace=true", content=data)
            if r.status_code != 422 or not re.search(pattern, r.json().get("message", "")):
                failures.append(f"import {name}: {r.status_code} {r.text[:300]}")
        assert not failures, "\n".join(failures)
        assert _snapshot(c) == before
        # A refused first observation does not leave a new empty cell behind.
        r = c.post("/observe", json=_obs(cell="fresh", objects=[{"type": "cube", "x": 9000, "y": 9000}]))
        assert r.status_code == 422
        assert c.get("/cells/fresh").status_code == 404 and _snapshot(c) == before
        metrics = c.get("/metrics").text
        assert not re.search(r'artgrid_http_requests_total\{[^}]*status="5\d\d"', metrics)
