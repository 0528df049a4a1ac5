"""Validation of what callers hand the network: grids, object lists, assembly sequences.

Everything is copied into fresh arrays, so the network never keeps a reference to caller data.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from . import kernels
from .mto import Objects
from .quantize import quantize

__all__ = ["InputObjects", "ObjectTuple", "Posed", "as_grid", "as_objects", "as_sequence"]

_FAST_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))

#: One object as the network takes it: (type id, x, y, rotation in degrees), workspace units.
ObjectTuple = tuple[int, float, float, float]


class Posed(Protocol):
    """An object that carries its pose as attributes (``service.perception.SceneObject`` is one)."""

    @property
    def type(self) -> int: ...

    @property
    def x(self) -> float: ...

    @property
    def y(self) -> float: ...

    @property
    def rotation(self) -> float: ...


#: The objects of one input as the network's public API takes them, in the order an assembly sequence indexes
#: them: :data:`ObjectTuple` tuples (what the service's hot path hands it) or posed objects.
InputObjects = Sequence[ObjectTuple] | Sequence[Posed]


def as_grid(grid: Any, shape: tuple[int, int]) -> npt.NDArray[np.float32]:
    """Return a quantised float32 copy of ``grid`` or raise ValueError naming the problem."""
    if (isinstance(grid, np.ndarray) and grid.dtype in _FAST_DTYPES and grid.ndim == 2
            and grid.shape == tuple(shape)):
        # One compiled pass; any problem falls through to the checks below, which name it.
        got = kernels.checked_quantize(grid)
        if got is not None:
            return got
    if isinstance(grid, str | bytes):
        raise ValueError("grid must be a 2-D numeric array, got a string")
    try:
        arr = np.array(grid, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"grid must be a 2-D numeric array: {exc}") from None
    if arr.ndim != 2:
        raise ValueError(f"grid must be 2-D with shape {shape}, got {arr.ndim}-D shape {arr.shape}")
    if arr.shape != tuple(shape):
        raise ValueError(f"grid must have shape {tuple(shape)}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError("grid contains NaN or infinite values")
    if arr.min() < 0.0 or arr.max() > 1.0:
        raise ValueError(f"grid values must lie in [0, 1], got [{arr.min():g}, {arr.max():g}]")
    out = quantize(arr.astype(np.float32))
    if not out.any():
        raise ValueError("grid has no activity: an input structure needs at least one nonzero cell")
    return out


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{where} must be a real number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{where} must be finite, got {value!r}")
    return out


def _type_id(where: str, value: Any) -> int:
    if isinstance(value, bool):
        raise ValueError(f"{where} must be an integer type id, got {value!r}")
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real) and math.isfinite(float(value)) and float(value).is_integer():
        return int(float(value))
    raise ValueError(f"{where} must be an integer type id, got {value!r}")


def as_objects(objects: Any) -> Objects:
    """Parse ``(type, x, y, rotation)`` tuples or objects with those attributes."""
    if objects is None:
        return Objects.empty()
    if isinstance(objects, str | bytes | Mapping) or not isinstance(objects, Iterable):
        raise ValueError(f"objects must be a sequence of (type, x, y, rotation), got {type(objects).__name__}")
    types: list[int] = []
    poses: list[tuple[float, float, float]] = []
    for k, obj in enumerate(objects):
        if type(obj) is tuple and len(obj) == 4:
            # The hot path's plain (int, float, float, float) tuples: accepted as the checks below would.
            t, x, y, rot = obj
            if (type(t) is int and type(x) is float and type(y) is float and type(rot) is float
                    and math.isfinite(x) and math.isfinite(y) and math.isfinite(rot)):
                types.append(t)
                poses.append((x, y, rot))
                continue
        where = f"objects[{k}]"
        if all(hasattr(obj, a) for a in ("type", "x", "y", "rotation")):
            fields = (obj.type, obj.x, obj.y, obj.rotation)
        elif isinstance(obj, Sequence | np.ndarray) and not isinstance(obj, str | bytes):
            if len(obj) != 4:
                raise ValueError(f"{where} must be (type, x, y, rotation), got {len(obj)} values")
            fields = tuple(obj)
        else:
            raise ValueError(f"{where} must be a (type, x, y, rotation) tuple or have those attributes")
        types.append(_type_id(f"{where}.type", fields[0]))
        poses.append((
            _number(f"{where}.x", fields[1]),
            _number(f"{where}.y", fields[2]),
            _number(f"{where}.rotation", fields[3]),
        ))
    return Objects(np.array(types, np.int64), np.array(poses, np.float64).reshape(-1, 3))


def as_sequence(sequence: Any, n_objects: int) -> tuple[int, ...] | None:
    """Validate an assembly order given as indices into the objects; empty means none."""
    if sequence is None:
        return None
    if isinstance(sequence, str | bytes | Mapping) or not isinstance(sequence, Iterable):
        raise ValueError(f"sequence must be a sequence of object indices, got {type(sequence).__name__}")
    out: list[int] = []
    for k, item in enumerate(sequence):
        if isinstance(item, bool) or not isinstance(item, numbers.Integral):
            raise ValueError(f"sequence[{k}] must be an integer index, got {item!r}")
        idx = int(item)
        if not 0 <= idx < n_objects:
            raise ValueError(f"sequence[{k}] = {idx} is out of range for {n_objects} objects")
        out.append(idx)
    if len(set(out)) != len(out):
        raise ValueError("sequence contains duplicate indices")
    return tuple(out) if out else None
