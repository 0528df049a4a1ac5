"""Detection measured against ground truth: the figures of a run over many shots.

A scene's detected objects are paired with its true objects by optimal assignment on centre
distance; a pair further apart than :data:`MATCH_RADIUS` units is no pair. A detected object
left unpaired is a **phantom**, a true object left unpaired is **missed**; the phantom rate is
phantoms per true object. A scene is **exact**
when it has no phantom, nothing missed and every pair of the right type. Rotation errors are
taken modulo the type's symmetry, for pairs of the right type.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from service.perception.catalog import Catalog

__all__ = ["MATCH_RADIUS", "Figures", "SceneScore", "score_scene"]

MATCH_RADIUS = 3.0
"""Largest centre distance (workspace units) at which a detection counts as a true object."""


@dataclass(frozen=True)
class SceneScore:
    """How one scene's detections compare with its truth."""

    truth: int
    found: int
    phantoms: int
    missed: int
    wrong_type: int
    centre_errors: tuple[float, ...]
    rotation_errors: tuple[float, ...]

    @property
    def exact(self) -> bool:
        """Same objects as the truth, each within the radius and of the right type."""
        return self.phantoms == 0 and self.missed == 0 and self.wrong_type == 0


def score_scene(
    truth: Sequence[Any], found: Sequence[Any], catalog: Catalog | None = None, radius: float = MATCH_RADIUS
) -> SceneScore:
    """Compare detections with the truth (objects with ``type``, ``x``, ``y``, ``rotation``)."""
    cat = catalog or Catalog.default()
    pairs: list[tuple[int, int]] = []
    if truth and found:
        dist = np.array([[float(np.hypot(t.x - f.x, t.y - f.y)) for f in found] for t in truth])
        # Every pair beyond the radius costs the same, so the assignment first pairs as many as it can.
        cost = np.where(dist <= radius, dist, 1e6)
        rows, cols = linear_sum_assignment(cost)
        pairs = [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if cost[r, c] <= radius]
    centre: list[float] = []
    rot: list[float] = []
    wrong = 0
    for a, b in pairs:
        t, f = truth[a], found[b]
        centre.append(float(np.hypot(t.x - f.x, t.y - f.y)))
        if cat.resolve(t.type) == cat.resolve(f.type):
            rot.append(cat[t.type].rotation_error(float(t.rotation), float(f.rotation)))
        else:
            wrong += 1
    return SceneScore(
        truth=len(truth),
        found=len(found),
        phantoms=len(found) - len(pairs),
        missed=len(truth) - len(pairs),
        wrong_type=wrong,
        centre_errors=tuple(centre),
        rotation_errors=tuple(rot),
    )


@dataclass
class Figures:
    """Totals over many scenes; :meth:`add` one :class:`SceneScore` at a time."""

    scenes: list[SceneScore] = field(default_factory=list)

    def add(self, s: SceneScore) -> None:
        """Count one more scene."""
        self.scenes.append(s)

    def extend(self, scores: Iterable[SceneScore]) -> None:
        """Count several scenes."""
        self.scenes.extend(scores)

    @property
    def objects(self) -> int:
        """True objects over all scenes."""
        return sum(s.truth for s in self.scenes)

    def as_dict(self) -> dict[str, float]:
        """The acceptance figures: rates in [0, 1], errors in units and degrees."""
        n = max(len(self.scenes), 1)
        objects = max(self.objects, 1)
        paired = sum(len(s.centre_errors) for s in self.scenes)
        centre = [e for s in self.scenes for e in s.centre_errors]
        rot = [e for s in self.scenes for e in s.rotation_errors]
        return {
            "scenes": float(len(self.scenes)),
            "objects": float(self.objects),
            "scenes_exact": sum(s.exact for s in self.scenes) / n,
            "phantoms": float(sum(s.phantoms for s in self.scenes)),
            "phantom_rate": sum(s.phantoms for s in self.scenes) / objects,
            "missed": float(sum(s.missed for s in self.scenes)),
            "type_accuracy": (paired - sum(s.wrong_type for s in self.scenes)) / max(paired, 1),
            "median_centre_error": statistics.median(centre) if centre else float("nan"),
            "median_rotation_error": statistics.median(rot) if rot else float("nan"),
            "max_centre_error": max(centre) if centre else float("nan"),
        }

    def summary(self) -> str:
        """One line of figures."""
        d = self.as_dict()
        return (
            f"{int(d['scenes'])} scenes, {int(d['objects'])} objects: exact {d['scenes_exact']:.1%}, "
            f"phantoms {int(d['phantoms'])} ({d['phantom_rate']:.2%}), missed {int(d['missed'])}, "
            f"type accuracy {d['type_accuracy']:.2%}, median centre error {d['median_centre_error']:.2f} units, "
            f"median rotation error {d['median_rotation_error']:.2f} deg"
        )
