"""Images cannot make the server spend unbounded memory or CPU, nor stall other requests behind them.

A real server under an address-space limit: an image over the pixel limit is refused before it is decoded, a
demonstration may carry only so many images and so much decoding CPU, and when every decoding slot is taken and
the queue for them is full, further image requests are answered 429 at once while object-list requests are served.
"""

from __future__ import annotations

import base64
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from service.perception import encode_image

from .conftest import SCENES, Spawner, memory_of, peak_rss

MiB = 1024 * 1024
PIXELS = 2048 * 2048  # the default --max-image-pixels
#: Decoding and detection cost about 40 bytes per pixel; one slot (--max-decodes 1) at the pixel limit, doubled.
BUDGET = 2 * 40 * PIXELS + 64 * MiB


def _png(side: int) -> str:
    return base64.b64encode(encode_image(np.full((side, side, 3), 255, np.uint8))).decode()


def test_image_budgets_answer_413_and_429_within_a_memory_budget(spawn: Spawner) -> None:
    # The CPU budget is far below what 16 decodes at the pixel limit cost on any machine (each one inflates and
    # scans 4 Mpx), so the demonstration below exceeds it however fast the detector becomes.
    s = spawn("--max-decodes", "1", "--max-decode-waiting", "1", "--image-cpu-seconds", "0.02",
              "--max-body-bytes", "8000000", address_space=3 * 1024 * MiB)
    big, limit = _png(4096), _png(2048)
    with s.client(timeout=120) as c:
        assert c.post("/observe", json={"cell": "k", "objects": SCENES["arch"]}).status_code == 200
        before = memory_of(c, "k")
        at_rest = peak_rss(s)

        r = c.post("/observe", json={"cell": "k", "mode": "recognize", "image": {"data": big}})
        assert r.status_code == 413 and "over the limit of 4194304" in r.json()["message"], r.text

        frames = [{"image": {"data": _png(64)}} for _ in range(17)]
        r = c.post("/demonstrations", json={"cell": "k", "frames": frames})
        assert r.status_code == 413 and "--max-image-frames" in r.json()["message"], r.text

        frames = [{"image": {"data": limit}} for _ in range(16)]
        r = c.post("/demonstrations", json={"cell": "k", "frames": frames})
        assert r.status_code == 413 and "--image-cpu-seconds" in r.json()["message"], r.text

        def recognize_image(_: int) -> int:
            body = {"cell": "k", "mode": "recognize", "image": {"data": limit}}
            return c.post("/observe", json=body).status_code

        with ThreadPoolExecutor(8) as pool:
            image_calls = [pool.submit(recognize_image, i) for i in range(8)]
            objects = c.post("/observe", json={"cell": "k", "mode": "recognize", "objects": SCENES["arch"]})
            codes = [f.result() for f in image_calls]
        assert objects.status_code == 200
        assert 429 in codes and set(codes) <= {413, 422, 429}, codes
        assert memory_of(c, "k") == before
        grown = peak_rss(s) - at_rest
        print(f"peak memory grew by {grown / MiB:.0f} MiB under the image attacks (budget {BUDGET / MiB:.0f} MiB)")
        assert grown < BUDGET
    assert "Traceback" not in s.log()
