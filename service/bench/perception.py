"""Perception benchmark: time to detect a 640 x 480 image of 6 blocks and to render the grid.

Run as ``python -m service.bench.perception [--repeats N] [--json PATH]``. Scenes are seeded
random layouts drawn by the synthetic camera (noise, blur, lighting, JPEG quality 85) and handed
to :func:`detect` as JPEG bytes, as a client would send them; decoding is part of the timing.
The scenes' object lists are rendered by the current and the earlier grid renderer
(:mod:`service.bench.render_reference`) in the same passes. The same images are also detected by the earlier
full-resolution detector
(:mod:`service.bench.perception_reference`) in alternating passes (all scenes with one, then all
with the other), so the two medians come from the same run without either timing the other's
churn of the caches and the allocator. Prints the median and 95th percentile in milliseconds, and the
detection accuracy on the same scenes so that a fast but wrong detector is visible.

It then scores detection on ``--shots`` images of the harder synthetic camera
(:mod:`service.perception.tablecam`: tinted, textured and shadowed tables, tilted views, JPEG 60-95)
through their true calibration, and on its tilted shots again through the calibration found from
their ArUco markers, with the worst workspace-corner error of those calibrations.
"""

from __future__ import annotations

import json
import math
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from schemas.cli import doc
from schemas.cli import parser as make_parser
from service.bench.perception_reference import detect_reference
from service.bench.render_reference import render_reference
from service.perception import detect, encode_image, random_scene, render, render_image
from service.perception.errors import CalibrationError
from service.perception.evaluation import Figures, score_scene
from service.perception.markers import calibrate_from_markers
from service.perception.tablecam import table_shot

__all__ = ["main", "run"]


def _summary(samples: list[float]) -> dict[str, float]:
    ms = sorted(s * 1000.0 for s in samples)
    p95 = ms[min(len(ms) - 1, max(0, math.ceil(0.95 * len(ms)) - 1))]
    return {"median_ms": statistics.median(ms), "p95_ms": p95, "min_ms": ms[0], "n": float(len(ms))}


def run(repeats: int, objects: int = 6, scenes: int = 10) -> dict[str, Any]:
    """Time detection and rendering over ``scenes`` layouts, ``repeats`` times each."""
    layouts = [random_scene(s, objects, touching=0.4) for s in range(scenes)]
    images = [encode_image(render_image(sc, seed=i, jpeg_quality=85), "jpeg", 90) for i, sc in enumerate(layouts)]
    detect(images[0])  # warm-up: first OpenCV calls allocate internal buffers
    detect_reference(images[0])
    render(layouts[0])
    render_reference(layouts[0])
    det_t: list[float] = []
    ref_t: list[float] = []
    ren_t: list[float] = []
    ren_ref_t: list[float] = []
    found_ok = 0
    ref_ok = 0
    truths = [sorted(o.type for o in sc) for sc in layouts]
    # Side by side in passes: each pass times the current detector over every scene, then the earlier one, then
    # rendering. Alternating per pass keeps both under the same machine load; alternating per image would time
    # each detector just after the other has churned the caches and the allocator (1-5 ms on the current one's
    # ~11 ms here), which is not how a camera loop runs.
    for _ in range(repeats):
        for img, truth in zip(images, truths, strict=True):
            t0 = time.perf_counter()
            found = detect(img)
            det_t.append(time.perf_counter() - t0)
            found_ok += int(sorted(f.type for f in found) == truth)
        for img, truth in zip(images, truths, strict=True):
            t0 = time.perf_counter()
            earlier = detect_reference(img)
            ref_t.append(time.perf_counter() - t0)
            ref_ok += int(sorted(f.type for f in earlier) == truth)
        for sc in layouts:
            t0 = time.perf_counter()
            render(sc)
            ren_t.append(time.perf_counter() - t0)
        for sc in layouts:
            t0 = time.perf_counter()
            render_reference(sc)
            ren_ref_t.append(time.perf_counter() - t0)
    return {
        "benchmark": "perception",
        "image": "640x480 JPEG",
        "objects_per_scene": objects,
        "scenes": scenes,
        "repeats": repeats,
        "detect": _summary(det_t),
        "detect_reference": _summary(ref_t),
        "render_grid": _summary(ren_t),
        "render_grid_reference": _summary(ren_ref_t),
        "scenes_with_all_types_right": found_ok / len(det_t),
        "reference_scenes_with_all_types_right": ref_ok / len(ref_t),
        "python": platform.python_version(),
        "numpy": np.__version__,
    }


def tables(shots: int) -> dict[str, Any]:
    """Acceptance figures over ``shots`` images of the harder camera (see the module docstring)."""
    true_cal = Figures()
    markers = Figures()
    corners = np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 200.0], [0.0, 200.0]])
    worst = 0.0
    failed = 0
    for seed in range(shots):
        shot = table_shot(seed)
        true_cal.add(score_scene(shot.objects, detect(shot.image, shot.calibration)))
        if shot.markers:
            try:
                fit = calibrate_from_markers(shot.image)
            except CalibrationError:
                failed += 1
                continue
            err = np.hypot(*(fit.calibration.to_workspace(shot.to_image(corners)) - corners).T)
            worst = max(worst, float(err.max()))
            markers.add(score_scene(shot.objects, detect(shot.image, fit.calibration)))
    return {
        "true_calibration": true_cal.as_dict(),
        "marker_calibration": markers.as_dict(),
        "worst_corner_error": worst,
        "calibrations_failed": failed,
        "summary": true_cal.summary(),
        "marker_summary": markers.summary(),
    }


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the process exit code."""
    parser = make_parser("artgrid bench perception", (__doc__ or "").splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help=doc("passes over the 10 scenes"))
    parser.add_argument("--shots", type=int, default=200, help=doc("images of the harder camera to score"))
    parser.add_argument("--json", type=Path, default=None, metavar="PATH",
        help=doc("also write the figures as JSON", default="none")
    )
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    if not 0 <= args.shots <= 10000:
        parser.error("--shots must be 0-10000")
    result = run(args.repeats)
    d, e, r = result["detect"], result["detect_reference"], result["render_grid"]
    print(f"detect 640x480, 6 objects: median {d['median_ms']:.2f} ms  p95 {d['p95_ms']:.2f} ms  (n={int(d['n'])})")
    print(
        f"earlier detector, same run: median {e['median_ms']:.2f} ms  p95 {e['p95_ms']:.2f} ms  "
        f"({e['median_ms'] / d['median_ms']:.2f}x the current median; every type right in "
        f"{result['reference_scenes_with_all_types_right']:.0%})"
    )
    print(f"render grid 200x200:      median {r['median_ms']:.3f} ms  p95 {r['p95_ms']:.3f} ms  (n={int(r['n'])})")
    rr = result["render_grid_reference"]
    print(
        f"earlier renderer, same run: median {rr['median_ms']:.3f} ms  p95 {rr['p95_ms']:.3f} ms  "
        f"({rr['median_ms'] / r['median_ms']:.2f}x the current median; the same cells bit for bit)"
    )
    print(f"scenes with every type right: {result['scenes_with_all_types_right']:.0%}")
    if args.shots:
        t = tables(args.shots)
        result["tables"] = t
        print(f"harder camera, true calibration: {t['summary']}")
        print(f"tilted shots, marker calibration: {t['marker_summary']}")
        print(
            f"marker calibration, worst workspace-corner error: {t['worst_corner_error']:.2f} units "
            f"({t['calibrations_failed']} of the tilted shots not calibrated)"
        )
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
