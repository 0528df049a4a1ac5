"""Image files are read as a viewer shows them, and a crafted one cannot flood the server's log.

Real server, multipart uploads: a PNG of many empty text chunks (each one a libpng warning) is refused before
decoding with a bounded log; the PNG metadata the decoder would warn about is left out of what it decodes; EXIF
orientation is applied (JPEG and PNG); a transparent background is white, not the black behind it.
"""

from __future__ import annotations

import io
import struct
import zlib
from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np
from PIL import Image

from service.perception import encode_image, render_image
from service.perception.camera import TABLE_BGR

from .conftest import Server, memory_of

#: A scene that looks different turned or mirrored (objects of three types off the centre lines).
SCENE = [("cube", 50.0, 60.0, 0.0), ("beam", 140.0, 60.0, 0.0), ("cylinder", 60.0, 150.0, 0.0)]
#: The same, as the service names the objects (type ids of the default catalog).
EXPECTED = [(100, 50.0, 60.0), (101, 140.0, 60.0), (102, 60.0, 150.0)]


def _chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)


def _with_text_chunks(png: bytes, n: int) -> bytes:
    """``png`` with ``n`` empty tEXt chunks after its IHDR (each is a "tEXt: too short" warning of libpng)."""
    ihdr_end = 8 + 8 + 13 + 4
    return png[:ihdr_end] + _chunk(b"tEXt", b"") * n + png[ihdr_end:]


def _observe(c: httpx.Client, data: bytes, mode: str = "recognize", kind: str = "image/png") -> httpx.Response:
    return c.post("/observe", data={"cell": "pics", "mode": mode}, files={"image": ("scene", data, kind)})


def _seen(reply: dict[str, Any]) -> list[tuple[int, float, float, float]]:
    return sorted((o["type"], o["x"], o["y"], o["confidence"]) for o in reply["objects"])


def _matches_scene(reply: dict[str, Any]) -> bool:
    seen = _seen(reply)
    return len(seen) == len(EXPECTED) and all(
        t == et and abs(x - ex) <= 3.0 and abs(y - ey) <= 3.0
        for (t, x, y, _), (et, ex, ey) in zip(seen, EXPECTED, strict=True)
    )


def _log_size(server: Server) -> int:
    assert server.log_path is not None
    return Path(server.log_path).stat().st_size


def test_many_empty_text_chunks_are_refused_without_flooding_the_log(server: Server) -> None:
    plain = encode_image(render_image(SCENE, 400, 400, seed=3))
    with server.client() as c:
        first = _observe(c, plain, "learn")
        assert first.status_code == 200, first.text
        before = memory_of(c, "pics")
        start = _log_size(server)
        flood = _with_text_chunks(plain, 200_000)  # 2.4 MB, far below the body limit
        for mode in ("learn", "recognize"):
            r = _observe(c, flood, mode)
            assert r.status_code == 422 and r.json()["error"] == "bad_input", r.text
            assert "chunks" in r.json()["message"], r.text
        # A few hundred text chunks are decoded, quietly: what the decoder gets is the pixel chunks.
        some = _observe(c, _with_text_chunks(plain, 500))
        assert some.status_code == 200 and _matches_scene(some.json()), some.text
        grown = _log_size(server) - start
        assert grown < 4096, (grown, server.log()[-2000:])
        assert memory_of(c, "pics") == before


def _turned_with_exif(img: np.ndarray, fmt: str) -> bytes:
    """``img`` stored a quarter turn anticlockwise, with EXIF orientation 6 (show it turned clockwise)."""
    pil = Image.fromarray(np.ascontiguousarray(np.rot90(img, 1)[:, :, ::-1]))
    exif = pil.getexif()
    exif[0x0112] = 6
    out = io.BytesIO()
    pil.save(out, fmt, exif=exif.tobytes(), **({"quality": 95} if fmt == "JPEG" else {}))
    return out.getvalue()


def _mirrored_with_exif(img: np.ndarray) -> bytes:
    """``img`` stored mirrored left to right, with EXIF orientation 2 (show it mirrored back)."""
    pil = Image.fromarray(np.ascontiguousarray(img[:, ::-1, ::-1]))
    exif = pil.getexif()
    exif[0x0112] = 2
    out = io.BytesIO()
    pil.save(out, "PNG", exif=exif.tobytes())
    return out.getvalue()


def test_exif_orientation_is_honoured(server: Server) -> None:
    img = render_image(SCENE, 400, 400, seed=3)
    with server.client() as c:
        first = _observe(c, encode_image(img), "learn")
        assert first.status_code == 200 and _matches_scene(first.json()), first.text
        before = memory_of(c, "pics")
        for name, data, kind in (
            ("JPEG turned, orientation 6", _turned_with_exif(img, "JPEG"), "image/jpeg"),
            ("PNG turned, orientation 6", _turned_with_exif(img, "PNG"), "image/png"),
            ("PNG mirrored, orientation 2", _mirrored_with_exif(img), "image/png"),
        ):
            r = _observe(c, data, kind=kind)
            assert r.status_code == 200, (name, r.text)
            assert _matches_scene(r.json()), (name, _seen(r.json()))
            assert r.json()["ga2"]["passed"], (name, r.text)  # the scene learned upright is recognised
        assert memory_of(c, "pics") == before


def test_a_transparent_background_is_white_not_black(server: Server) -> None:
    img = render_image(SCENE, 400, 400, seed=3, noise=0.0, blur=0.0, lighting=0.0)
    table = np.abs(img.astype(np.int16) - np.array(TABLE_BGR, dtype=np.int16)).max(axis=2) <= 3
    rgba = np.dstack([img, np.where(table, 0, 255).astype(np.uint8)])
    rgba[table, :3] = 0  # what drawing programs leave behind transparent pixels
    ok, buf = cv2.imencode(".png", rgba)
    assert ok
    on_white = img.copy()
    on_white[table] = 255
    with server.client() as c:
        first = _observe(c, encode_image(img), "learn")
        assert first.status_code == 200, first.text
        reference = _observe(c, encode_image(on_white))
        assert reference.status_code == 200 and _matches_scene(reference.json()), reference.text
        r = _observe(c, buf.tobytes())
        assert r.status_code == 200 and _matches_scene(r.json()), r.text
        # Seen exactly as the same picture on white: the blocks' outlines are not lost in a black background.
        for (_, _, _, conf), (_, _, _, ref) in zip(_seen(r.json()), _seen(reference.json()), strict=True):
            assert abs(conf - ref) <= 0.02, (_seen(r.json()), _seen(reference.json()))
