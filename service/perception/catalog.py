"""The object catalog: block types, their footprints, colours and rotational symmetry.

The default catalog is the design's table of part types, :data:`schemas.parts.PART_TYPES`; a catalog file
(below) replaces it for a service that works with other blocks.

A type's footprint is given in workspace units at scale 1 and rotation 0, centred on its
centroid, in the workspace frame (x right, y down). Rotations are degrees counter-clockwise as
seen in the image, so a rotation of +90 turns the local x axis to point toward -y.

``size`` is the footprint's extent at rotation 0 as ``(along x, along y)``:
a square ``(s, s)``, a rectangle ``(length, width)``, a disc ``(d, d)`` and an equilateral
triangle ``(side, side * sqrt(3) / 2)``. A triangle at rotation 0 has its base parallel to x and
its apex toward -y (up in the image).

``symmetry_deg`` is the rotation period of the footprint: 90 for a square, 180 for a
rectangle, 120 for an equilateral triangle and 0 for a disc, where 0 means that every rotation
gives the same footprint (the rotation carries no information).

Catalog files are JSON or YAML::

    types:
      - {id: 100, name: cube, shape: square, size: 20, colour: "#dc2828"}
      - {id: 101, name: beam, shape: rectangle, size: [40, 20], colour: [40, 80, 220]}

``size`` is one number for square, disc (diameter) and triangle (side), or ``[length, width]``
for a rectangle. Colours are ``"#rrggbb"`` or ``[r, g, b]`` (RGB order, 0-255). ``symmetry_deg``
may be given; it defaults to the shape's own symmetry.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast, get_args

import numba
import numpy as np

from schemas.files import load_structured
from schemas.parts import PART_TYPES, Shape
from service.perception.errors import CatalogError, UnknownObjectType

__all__ = ["SHAPES", "Catalog", "ObjectType", "Shape", "placed_footprints"]

SHAPES: tuple[Shape, ...] = get_args(Shape)

_SHAPE_SYMMETRY: dict[str, float] = {"square": 90.0, "rectangle": 180.0, "disc": 0.0, "triangle": 120.0}

# Enough vertices that the polygon's area is within 0.1 % of the disc's at any scale used here.
_DISC_VERTICES = 96


@dataclass(frozen=True)
class ObjectType:
    """One block type of the catalog.

    Parameters
    ----------
    id : int
        Numeric type id used in object lists and MTOs.
    name : str
        Unique lower-case name (``"cube"``).
    shape : {'square', 'rectangle', 'disc', 'triangle'}
        Footprint shape.
    size : tuple of float
        Extent at rotation 0 and scale 1, ``(along x, along y)``, workspace units.
    colour : tuple of int
        Fill colour in synthetic images, RGB 0-255.
    symmetry_deg : float
        Rotation period of the footprint in degrees; 0 means any rotation is equivalent.
    """

    id: int
    name: str
    shape: Shape
    size: tuple[float, float]
    colour: tuple[int, int, int]
    symmetry_deg: float

    @property
    def area(self) -> float:
        """Footprint area at scale 1, in square workspace units."""
        w, h = self.size
        if self.shape == "disc":
            return math.pi * w * w / 4.0
        if self.shape == "triangle":
            return 0.5 * w * h
        return w * h

    @property
    def colour_bgr(self) -> tuple[int, int, int]:
        """Fill colour in OpenCV channel order."""
        r, g, b = self.colour
        return (b, g, r)

    def local_polygon(self) -> np.ndarray:
        """Footprint vertices at scale 1 and rotation 0 around the centroid, shape (N, 2)."""
        return _local_polygon(self.shape, self.size).copy()

    def footprint(self, x: float, y: float, rotation: float = 0.0, scale: float = 1.0) -> np.ndarray:
        """Footprint polygon in workspace units for a pose, shape (N, 2), vertices in order.

        Parameters
        ----------
        x, y : float
            Centroid in workspace units (x right, y down).
        rotation : float
            Degrees counter-clockwise as seen in the image.
        scale : float
            Uniform size factor.
        """
        t = math.radians(rotation)
        c, s = math.cos(t), math.sin(t)
        local = _local_polygon(self.shape, self.size)
        if len(local) <= _SHORT:
            # The same operations on plain floats, vertex by vertex (each product and sum rounded once, as numpy
            # rounds them): bit for bit the array form below, without its per-call cost for a handful of vertices.
            out = []
            for lx, ly in _local_vertices(self.shape, self.size):
                px, py = lx * scale, ly * scale
                out.append((px * c + py * s + x, -px * s + py * c + y))
            return np.array(out, dtype=np.float64)
        p = local * scale
        # With y pointing down, a visually counter-clockwise turn maps local (1, 0) to (c, -s).
        rx = p[:, 0] * c + p[:, 1] * s
        ry = -p[:, 0] * s + p[:, 1] * c
        return np.stack([rx + x, ry + y], axis=1)

    def normalise_rotation(self, rotation: float) -> float:
        """Map a rotation into ``[0, symmetry_deg)``; 0 for a fully symmetric type."""
        if self.symmetry_deg <= 0:
            return 0.0
        r = math.fmod(rotation, self.symmetry_deg)
        if r < 0:
            r += self.symmetry_deg
        # fmod can return the period itself for values a hair below a multiple of it.
        return 0.0 if r >= self.symmetry_deg else r

    def rotation_error(self, a: float, b: float) -> float:
        """Smallest absolute difference between two rotations of this type, modulo its symmetry."""
        if self.symmetry_deg <= 0:
            return 0.0
        d = abs(math.fmod(a - b, self.symmetry_deg))
        return min(d, self.symmetry_deg - d)


#: Polygons of at most this many vertices are turned on plain floats (:meth:`ObjectType.footprint`).
_SHORT = 8


def _place(local: Any, starts: Any, poses: Any, out: Any) -> None:
    # Polygon k's local vertices ``local[starts[k]:starts[k + 1]]`` placed at ``poses[k] = (cos, sin, x, y,
    # scale)`` into ``out``: the operations of :meth:`ObjectType.footprint` in its order (each product and sum
    # rounded once, no fused multiply-adds), so every vertex comes out bit for bit as that method gives it.
    for k in range(starts.shape[0] - 1):
        c = poses[k, 0]
        s = poses[k, 1]
        x = poses[k, 2]
        y = poses[k, 3]
        scale = poses[k, 4]
        for i in range(starts[k], starts[k + 1]):
            px = local[i, 0] * scale
            py = local[i, 1] * scale
            out[i, 0] = (px * c + py * s) + x
            out[i, 1] = ((-px) * s + py * c) + y


_place_k = numba.njit(
    numba.void(numba.float64[:, ::1], numba.int64[::1], numba.float64[:, ::1], numba.float64[:, ::1]),
    nogil=True, cache=True, boundscheck=False,
)(_place)


def placed_footprints(placed: Sequence[tuple[ObjectType, float, float, float, float]]
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The footprints of several ``(type, x, y, rotation, scale)`` in one array of vertices ``(N, 2)``, polygon
    ``k`` in rows ``starts[k]:starts[k + 1]``: each polygon bit for bit :meth:`ObjectType.footprint` of its pose,
    in one compiled pass (the grid renderer's input; that method takes about 5 us a block, one array each).

    Returns
    -------
    vertices, starts
        ``float64`` ``(N, 2)`` and ``int64`` ``(len(placed) + 1,)``.
    """
    locals_ = []
    poses = np.empty((len(placed), 5), np.float64)
    for k, (t, x, y, rotation, scale) in enumerate(placed):
        locals_.append(_local_polygon(t.shape, t.size))
        r = math.radians(rotation)
        poses[k] = (math.cos(r), math.sin(r), x, y, scale)
    starts = np.zeros(len(placed) + 1, np.int64)
    if not locals_:
        return np.zeros((0, 2), np.float64), starts
    np.cumsum([len(v) for v in locals_], out=starts[1:])
    local = np.concatenate(locals_)
    out = np.empty_like(local)
    _place_k(local, starts, poses, out)
    return out, starts


@functools.lru_cache(maxsize=256)
def _local_vertices(shape: str, size: tuple[float, float]) -> tuple[tuple[float, float], ...]:
    return tuple((float(a), float(b)) for a, b in _local_polygon(shape, size).tolist())


@functools.lru_cache(maxsize=256)
def _local_polygon(shape: str, size: tuple[float, float]) -> np.ndarray:
    # Computed once per shape and size (read-only): every footprint of a type starts from the same vertices.
    w, h = size
    if shape in ("square", "rectangle"):
        p = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]], dtype=np.float64)
    elif shape == "disc":
        t = np.linspace(0.0, 2.0 * math.pi, _DISC_VERTICES, endpoint=False)
        # A polygon inscribed in the circle loses area; scaling the radius keeps the area exact.
        r = (w / 2.0) * math.sqrt((2.0 * math.pi / _DISC_VERTICES) / math.sin(2.0 * math.pi / _DISC_VERTICES))
        p = np.stack([r * np.cos(t), r * np.sin(t)], axis=1)
    else:
        # Triangle: centroid at the origin, apex toward -y, base at +h/3.
        p = np.array([[0.0, -2.0 * h / 3.0], [w / 2.0, h / 3.0], [-w / 2.0, h / 3.0]], dtype=np.float64)
    p.setflags(write=False)
    return p


def _default_types() -> tuple[ObjectType, ...]:
    return tuple(ObjectType(p.id, p.name, p.shape, p.size, p.colour, p.symmetry_deg) for p in PART_TYPES)


class Catalog:
    """An immutable set of object types addressed by id or by name.

    Parameters
    ----------
    types : iterable of ObjectType
        The types; ids and names (case-insensitive) must be unique.

    Examples
    --------
    >>> cat = Catalog.default()
    >>> cat.resolve("beam"), cat[102].shape
    (101, 'disc')
    """

    def __init__(self, types: tuple[ObjectType, ...] | list[ObjectType]) -> None:
        by_id: dict[int, ObjectType] = {}
        by_name: dict[str, ObjectType] = {}
        for t in types:
            if t.id in by_id:
                raise CatalogError(f"duplicate object type id {t.id}")
            key = t.name.lower()
            if key in by_name:
                raise CatalogError(f"duplicate object type name {t.name!r}")
            by_id[t.id] = t
            by_name[key] = t
        if not by_id:
            raise CatalogError("a catalog needs at least one object type")
        self._by_id = by_id
        self._by_name = by_name

    @classmethod
    def default(cls) -> Catalog:
        """The four blocks of the design: cube 100, beam 101, cylinder 102, prism 103."""
        return cls(_default_types())

    @classmethod
    def from_file(cls, path: str | Path) -> Catalog:
        """Load a catalog from a ``.json``, ``.yaml`` or ``.yml`` file (see the module docstring)."""
        try:
            data = load_structured(path, "catalog file")
        except ValueError as exc:
            raise CatalogError(str(exc)) from None
        return cls.from_mapping(data)

    @classmethod
    def from_mapping(cls, data: object) -> Catalog:
        """Build a catalog from parsed JSON/YAML: ``{"types": [ {...}, ... ]}`` or a bare list."""
        entries: object = data.get("types") if isinstance(data, Mapping) else data
        if not isinstance(entries, list) or not entries:
            raise CatalogError("catalog must be a non-empty list of types or a mapping with a 'types' list")
        return cls([_parse_type(e, i) for i, e in enumerate(entries)])

    def to_mapping(self) -> dict[str, Any]:
        """A JSON/YAML-ready description that :meth:`from_mapping` reads back unchanged."""
        out = []
        for t in self:
            size: float | list[float] = [t.size[0], t.size[1]] if t.shape == "rectangle" else t.size[0]
            out.append(
                {
                    "id": t.id,
                    "name": t.name,
                    "shape": t.shape,
                    "size": size,
                    "colour": list(t.colour),
                    "symmetry_deg": t.symmetry_deg,
                }
            )
        return {"types": out}

    def resolve(self, type_or_name: int | str) -> int:
        """Type id for an id or a name (names are case-insensitive; digit strings are ids)."""
        return self.get(type_or_name).id

    def get(self, type_or_name: int | str) -> ObjectType:
        """The :class:`ObjectType` for an id or a name; :class:`UnknownObjectType` if absent."""
        if isinstance(type_or_name, bool):
            raise UnknownObjectType(f"object type must be an id or a name, not {type_or_name!r}")
        if isinstance(type_or_name, (int, np.integer)):
            t = self._by_id.get(int(type_or_name))
        elif isinstance(type_or_name, str):
            key = type_or_name.strip()
            t = self._by_id.get(int(key)) if key.isdigit() else self._by_name.get(key.lower())
        else:
            raise UnknownObjectType(f"object type must be an id or a name, not {type(type_or_name).__name__}")
        if t is None:
            known = ", ".join(f"{u.id} {u.name}" for u in self)
            raise UnknownObjectType(f"unknown object type {type_or_name!r} (known: {known})")
        return t

    def __getitem__(self, type_or_name: int | str) -> ObjectType:
        return self.get(type_or_name)

    def __contains__(self, type_or_name: object) -> bool:
        try:
            self.get(cast("int | str", type_or_name))
        except UnknownObjectType:
            return False
        return True

    def __iter__(self) -> Iterator[ObjectType]:
        return iter(sorted(self._by_id.values(), key=lambda t: t.id))

    def __len__(self) -> int:
        return len(self._by_id)

    @property
    def ids(self) -> tuple[int, ...]:
        """Type ids in ascending order."""
        return tuple(sorted(self._by_id))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Catalog) and self._by_id == other._by_id

    def __hash__(self) -> int:
        return hash(tuple(self))

    def __repr__(self) -> str:
        return "Catalog(" + ", ".join(f"{t.id}:{t.name}" for t in self) + ")"


def _parse_colour(value: object, where: str) -> tuple[int, int, int]:
    if isinstance(value, str):
        s = value.strip().lstrip("#")
        if len(s) == 6:
            try:
                return (int(s[0:2], 16), int(s[2:4], 16), int(s[4:6], 16))
            except ValueError:
                pass
        raise CatalogError(f"{where}: colour {value!r} is not '#rrggbb'")
    if isinstance(value, (list, tuple)) and len(value) == 3:
        try:
            rgb = [int(v) for v in value]
        except (TypeError, ValueError):
            rgb = [-1]
        if all(0 <= v <= 255 for v in rgb) and len(rgb) == 3:
            return (rgb[0], rgb[1], rgb[2])
    raise CatalogError(f"{where}: colour {value!r} must be '#rrggbb' or [r, g, b] with values 0-255")


def _positive(value: object, where: str, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CatalogError(f"{where}: {what} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise CatalogError(f"{where}: {what} must be positive and finite, got {value!r}")
    return v


def _parse_type(entry: object, index: int) -> ObjectType:
    where = f"catalog type #{index}"
    if not isinstance(entry, Mapping):
        raise CatalogError(f"{where} must be a mapping, got {type(entry).__name__}")
    for key in ("id", "name", "shape", "size"):
        if key not in entry:
            raise CatalogError(f"{where}: missing field {key!r}")
    tid = entry["id"]
    if isinstance(tid, bool) or not isinstance(tid, int):
        raise CatalogError(f"{where}: id must be an integer, got {tid!r}")
    name = entry["name"]
    if not isinstance(name, str) or not name.strip() or name.strip().isdigit():
        raise CatalogError(f"{where}: name must be a non-numeric string, got {name!r}")
    where = f"catalog type {tid} {name!r}"
    shape = entry["shape"]
    if shape not in SHAPES:
        raise CatalogError(f"{where}: shape {shape!r} is not one of {', '.join(SHAPES)}")
    raw = entry["size"]
    if shape == "rectangle":
        if not isinstance(raw, (list, tuple)) or len(raw) != 2:
            raise CatalogError(f"{where}: a rectangle's size must be [length, width], got {raw!r}")
        size = (_positive(raw[0], where, "length"), _positive(raw[1], where, "width"))
    else:
        if isinstance(raw, (list, tuple)):
            if len(raw) != 2 or raw[0] != raw[1] or shape == "triangle":
                raise CatalogError(f"{where}: a {shape}'s size must be a single number, got {raw!r}")
            raw = raw[0]
        s = _positive(raw, where, "size")
        size = (s, s * math.sqrt(3.0) / 2.0) if shape == "triangle" else (s, s)
    colour_raw = entry.get("colour", entry.get("color"))
    if colour_raw is None:
        raise CatalogError(f"{where}: missing field 'colour'")
    colour = _parse_colour(colour_raw, where)
    sym_raw = entry.get("symmetry_deg", _SHAPE_SYMMETRY[shape])
    if isinstance(sym_raw, bool) or not isinstance(sym_raw, (int, float)) or not 0 <= float(sym_raw) <= 360:
        raise CatalogError(f"{where}: symmetry_deg must be a number in [0, 360], got {sym_raw!r}")
    return ObjectType(tid, name.strip(), cast(Shape, shape), size, colour, float(sym_raw))
