"""Crafted snapshots are refused before they cost memory: a real server under an address-space limit.

Every snapshot here is a real export with one thing changed. Each must be answered 413 or 422 naming the problem,
leave every memory as it was and create no cell, and the server's peak memory must stay within the budget the
README states (about four times ``--max-import-bytes`` beyond its memory at rest).
"""

from __future__ import annotations

import io
import json
import zipfile
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from service.store import decode, encode

from .conftest import SCENES, Spawner, memory_of, peak_rss

MiB = 1024 * 1024
IMPORT_LIMIT = 16 * MiB
ADDRESS_SPACE = 3 * 1024 * MiB  # the server at rest maps ~0.9 GB (thread stacks, arenas); a 2**62 set cannot fit
BUDGET = 4 * IMPORT_LIMIT + 64 * MiB


def _export(state: dict[str, Any], extra: dict[str, Any]) -> bytes:
    return encode(state, extra, compress=True)


def _variants(original: bytes) -> dict[str, tuple[bytes, int, str]]:
    snap = decode(original)

    def changed(**kw: Any) -> tuple[dict[str, Any], dict[str, Any]]:
        state = dict(snap.state)
        extra = json.loads(json.dumps(snap.extra))
        for key, value in kw.items():
            if key == "log":
                extra["log"] = value
            else:
                state[key.replace("__", ".")] = value
        return state, extra

    out: dict[str, tuple[bytes, int, str]] = {}
    out["next_id 2**62"] = (_export(*changed(next_id=2**62)), 422, "next_id")
    for bad in (70000, -5):
        types = snap.state["ga2.mto_types"].copy()
        types[0] = bad
        out[f"MTO type {bad}"] = (_export(*changed(ga2__mto_types=types)), 422, f"unknown object type {bad}")
    empty = {k: v for k, v in snap.state.items()}
    empty.update({"next_id": 0, "n_events": 0, "config": {**snap.state["config"], "shape": [4096, 4096]}})
    for level in ("ga1", "ga2"):
        empty[f"{level}.weights"] = np.zeros((0, 4096, 4096), np.float32)
        for key, dtype in (("ids", np.int64), ("counts", np.int64), ("parents", np.int64),
                           ("mto_types", np.int64), ("mto_activity", np.float64)):
            empty[f"{level}.{key}"] = np.zeros(0, dtype)
        empty[f"{level}.mto_offsets"] = np.zeros(1, np.int64)
        empty[f"{level}.mto_poses"] = np.zeros((0, 3), np.float64)
        empty[f"{level}.sequences"] = []
    out["grid 4096 x 4096"] = (_export(empty, {**snap.extra, "log": []}), 422, "max-grid-side")
    out["grid 100000 x 100000"] = (
        _export({**empty, "config": {**snap.state["config"], "shape": [100000, 100000]}}, {**snap.extra, "log": []}),
        422, "max-grid-side",
    )
    log = snap.extra["log"]
    for field, index, value, text in (("scale 0", 4, 0.0, "scale"), ("x 1e300", 1, 1e300, "must lie in")):
        rows = json.loads(json.dumps(log))
        rows[0]["objects"][0][index] = value
        out[f"log row {field}"] = (_export(*changed(log=rows)), 422, text)
    unrelated = json.loads(json.dumps(log))
    unrelated[0], unrelated[1] = unrelated[1], unrelated[0]
    out["log unrelated to the state"] = (_export(*changed(log=unrelated)), 422, "not what its log learns")
    out["npy header of 1e12"] = (_forged_header(original), 422, "declares shape")
    out["zip bomb"] = (_bomb(original, 64 * MiB), 422, "more than the limit")
    return out


def _rewrite(original: bytes, replace: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(original)) as src, zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            dst.writestr(info.filename, replace.get(info.filename, src.read(info.filename)))
    return buf.getvalue()


def _forged_header(original: bytes) -> bytes:
    member = io.BytesIO()
    np.lib.format.write_array_header_1_0(member, {"descr": "<f4", "fortran_order": False, "shape": (10**12,)})
    member.write(b"\0" * 16)
    return _rewrite(original, {"a0.npy": member.getvalue()})


def _bomb(original: bytes, size: int) -> bytes:
    member = io.BytesIO()
    np.lib.format.write_array_header_1_0(member, {"descr": "|u1", "fortran_order": False, "shape": (size,)})
    member.write(bytes(size))
    return _rewrite(original, {"a0.npy": member.getvalue()})


def test_crafted_snapshots_are_refused_within_a_memory_budget(spawn: Spawner) -> None:
    s = spawn("--max-import-bytes", str(IMPORT_LIMIT), address_space=ADDRESS_SPACE)
    with s.client(timeout=120) as c:
        for name in ("arch", "tower", "row"):
            assert c.post("/observe", json={"cell": "src", "objects": SCENES[name]}).status_code == 200
        original = c.get("/cells/src/export").content
        before = memory_of(c, "src")
        variants = _variants(original)
        at_rest = peak_rss(s)

        failures = []
        for name, (data, status, text) in variants.items():
            r = c.post("/cells/t/import", content=data)
            if r.status_code != status or text not in r.json().get("message", ""):
                failures.append(f"{name}: {r.status_code} {r.text[:200]}")
        # Five bombs at once: one is checked at a time, none is a server error.
        bomb = variants["zip bomb"][0]
        with ThreadPoolExecutor(5) as pool:
            codes = list(pool.map(lambda _: c.post("/cells/t/import", content=bomb).status_code, range(5)))
        assert codes == [422] * 5, codes
        assert not failures, "\n".join(failures)

        assert c.get("/cells/t").status_code == 404
        assert memory_of(c, "src") == before
        grown = peak_rss(s) - at_rest
        print(f"peak memory grew by {grown / MiB:.1f} MiB under the import attacks (budget {BUDGET / MiB:.0f} MiB)")
        assert grown < BUDGET, f"the server grew by {grown / MiB:.0f} MiB under the import attacks"
        # The untouched export still imports: the checks refuse what is wrong, not what is big enough to matter.
        r = c.post("/cells/t/import", content=original)
        assert r.status_code == 200, r.text
        assert memory_of(c, "t")[0] == before[0]
    assert s.stop() in (0, -15)
