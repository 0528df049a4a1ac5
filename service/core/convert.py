"""Translation between the wire models (:mod:`schemas`) and the network's and perception's records.

Nothing here does I/O. Values that come out of the network are clamped into the ranges the reply models allow
(angles folded into [-180, 180) only when outside the schema's range, coordinates limited to the workspace
bounds of the schema) so that a learned memory can never make a reply fail validation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from pydantic import TypeAdapter

import schemas
from schemas import MAX_COORD, MAX_OBJECTS
from service.artgrid import ARTgridConfig, ARTgridResult, Candidate, CategoryView, LevelResult, MTOEntry
from service.core.errors import BadInput
from service.perception.catalog import Catalog
from service.perception.errors import UnknownObjectType
from service.perception.objects import Scene, SceneObject
from service.store import LoggedObject

__all__ = [
    "category_info",
    "config_from_schema",
    "level_outcome",
    "reply_from_result",
    "resolve_objects",
]


def _unit(v: float) -> float:
    return 0.0 if not math.isfinite(v) else min(1.0, max(0.0, float(v)))


def _signed(v: float) -> float:
    return 0.0 if not math.isfinite(v) else min(1.0, max(-1.0, float(v)))


def _coord(v: float) -> float:
    return min(MAX_COORD, max(-MAX_COORD, float(v)))


def _angle(v: float) -> float:
    v = float(v)
    return v if -3600.0 <= v <= 3600.0 else (v + 180.0) % 360.0 - 180.0


def config_from_schema(config: schemas.CellConfig | None, base: ARTgridConfig | None = None) -> ARTgridConfig:
    """The network configuration for a cell: ``base`` (default: the network defaults) with the given fields.

    Raises
    ------
    BadInput
        A combination the network refuses (e.g. ``d_min >= d_max``, RAS weights not summing to 1 in absolute
        value); the message is the network's.
    """
    cfg = base or ARTgridConfig()
    if config is None:
        return cfg
    overrides: dict[str, Any] = {}
    for level in ("ga1", "ga2"):
        params = getattr(config, level)
        if params is not None:
            for key, value in params.model_dump(exclude_none=True).items():
                overrides[f"{level}.{key}"] = value
    for key in ("registration", "align_window", "align_policy", "flat", "choice"):
        value = getattr(config, key)
        if value is not None:
            overrides[key] = value
    try:
        return cfg.with_overrides(overrides)
    except ValueError as exc:
        raise BadInput(f"invalid cell configuration: {exc}") from None


def resolve_objects(objects: Sequence[schemas.ObjectPose], catalog: Catalog) -> list[SceneObject]:
    """Resolve type names/ids through the catalog; BadInput names the first unknown type and its index."""
    out: list[SceneObject] = []
    for i, o in enumerate(objects):
        try:
            tid = catalog.resolve(o.type)
        except UnknownObjectType as exc:
            raise BadInput(f"objects[{i}]: {exc}") from None
        out.append(SceneObject(tid, float(o.x), float(o.y), float(o.rotation), float(o.scale)))
    return out


def logged(objects: Scene) -> list[LoggedObject]:
    """The log form of resolved or detected objects."""
    return [(int(o.type), float(o.x), float(o.y), float(o.rotation), float(o.scale)) for o in objects]


def _level(r: LevelResult) -> dict[str, Any]:
    return {
        "category": r.category, "resonance": _unit(r.resonance), "gain": _signed(r.gain), "score": _unit(r.score),
        "vigilance": _unit(r.vigilance), "created": bool(r.created), "passed": bool(r.passed),
    }


def level_outcome(r: LevelResult) -> schemas.LevelOutcome:
    """LevelResult -> LevelOutcome."""
    return schemas.LevelOutcome.model_validate(_level(r))


def _candidates(cands: Sequence[Candidate]) -> list[dict[str, Any]]:
    return [
        {"category": c.category, "resonance": _unit(c.resonance), "gain": _signed(c.gain), "score": _unit(c.score),
         "passed": bool(c.passed)}
        for c in cands[:64]
    ]


def _mto(entries: Sequence[MTOEntry]) -> list[dict[str, Any]]:
    return [
        {"index": i, "type": e.type, "x": _coord(e.x), "y": _coord(e.y), "rotation": _angle(e.rotation),
         "activity": _unit(e.activity)}
        for i, e in enumerate(entries)
    ]


def _steps(
    mto: Sequence[MTOEntry], sequence: Sequence[int] | None, offset: tuple[float, float]
) -> list[dict[str, Any]]:
    if not sequence:
        return []
    dx, dy = offset
    steps: list[dict[str, Any]] = []
    for idx in sequence:
        if not 0 <= idx < len(mto):
            continue  # the network keeps sequences consistent with the MTO; never trust it to crash a reply
        e = mto[idx]
        steps.append(
            {"step": len(steps) + 1, "mto_index": idx, "type": e.type, "x": _coord(e.x), "y": _coord(e.y),
             "rotation": _angle(e.rotation), "x_obs": _coord(e.x - dx), "y_obs": _coord(e.y - dy),
             "activity": _unit(e.activity)}
        )
    return steps


def _seen(o: Any, conf: float, catalog: Catalog) -> dict[str, Any]:
    return {
        "type": int(o.type), "name": catalog[int(o.type)].name[:64], "x": _coord(o.x), "y": _coord(o.y),
        "rotation": _angle(o.rotation), "scale": min(4.0, max(0.25, float(o.scale))), "confidence": _unit(conf),
    }


_SEEN_LIST: TypeAdapter[list[schemas.SeenObject]] = TypeAdapter(list[schemas.SeenObject])


def seen(objects: Sequence[Any], catalog: Catalog, confidences: Sequence[float] | None = None) -> list[
    schemas.SeenObject
]:
    """Resolved or detected objects as SeenObject (observation frame)."""
    out = []
    for i, o in enumerate(objects[:MAX_OBJECTS]):
        conf = getattr(o, "confidence", None)
        if conf is None:
            conf = 1.0 if confidences is None else confidences[i]
        out.append(_seen(o, conf, catalog))
    return _SEEN_LIST.validate_python(out)


def reply_from_result(
    result: ARTgridResult,
    *,
    cell: str,
    mode: schemas.Mode,
    observation_id: int | None,
    cell_created: bool,
    objects: list[schemas.SeenObject],
    served_by: str | None,
    disappeared: list[schemas.SeenObject] | None = None,
) -> schemas.ObserveReply:
    """Build the reply of one observation from the network's result.

    The reply is validated in one pass over plain values (each nested model built by that pass), which is
    several times cheaper than building and validating each nested model on its own.
    """
    offset = (float(result.offset[0]), float(result.offset[1]))
    return schemas.ObserveReply.model_validate(
        {
            "cell": cell,
            "observation_id": observation_id,
            "mode": mode,
            "cell_created": cell_created,
            "recognized": bool(result.recognized),
            "ga1": _level(result.ga1),
            "ga2": _level(result.ga2),
            "ga1_candidates": _candidates(result.ga1_candidates),
            "ga2_candidates": _candidates(result.ga2_candidates),
            "objects": objects,
            "offset": (_coord(offset[0]), _coord(offset[1])),
            "mto": _mto(result.mto),
            "assembly_sequence": _steps(result.mto, result.sequence, offset),
            "disappeared": disappeared or [],
            "served_by": served_by,
        }
    )


def category_info(cell: str, view: CategoryView) -> schemas.CategoryInfo:
    """CategoryView -> CategoryInfo (sequence in the registered frame: x_obs = x)."""
    return schemas.CategoryInfo.model_validate(
        {
            "id": view.id, "level": view.level, "parent": view.parent, "children": list(view.children),
            "count": view.count, "mto": _mto(view.mto),
            "assembly_sequence": _steps(view.mto, view.sequence, (0.0, 0.0)),
            "prototype_url": f"/cells/{cell}/categories/{view.id}/prototype.png",
        }
    )


def prototype_png(prototype: np.ndarray) -> bytes:
    """A prototype (float32 in [0, 1]) as an 8-bit grey PNG, white = activity 1."""
    import cv2

    img = np.clip(np.nan_to_num(prototype, nan=0.0) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return bytes(buf.tobytes())
