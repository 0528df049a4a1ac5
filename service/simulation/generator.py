"""Random input structure sets for the Section 5 experiments, drawn from known families.

The paper's generator varies the position and orientation of each block, scales within +-15 %,
and the number and types of blocks. To make the generating class known (so that clusterings can
be scored against it, beyond the paper), every structure here is a member of a *family*:

- A family template is a tree of 3-7 blocks. The first block sits at the origin; each further
  block picks a parent among the blocks placed so far, a direction, a type and an orientation,
  and slides in from that direction until it just touches its parent. A block that would overlap
  another one is redrawn. Each block gets a template scale in ``[0.85, 1.15]``.
- A member re-runs the same placement with jitter: every direction and orientation moves by up to
  ``angle_jitter`` degrees and every scale by up to ``scale_jitter`` (relative), kept within
  +-15 % of the catalog size. Contact therefore holds exactly, and block positions move by a few
  units as a consequence. With probability ``p_drop`` one leaf block is left out, with ``p_add``
  one random block is attached to a random block. Both default to 0, so that the paper's tables
  stay comparable: with centroid registration, adding or dropping a block moves the whole
  structure by several units and such a member forms a Ga1 category of its own; the experiment's
  robustness table runs ``p_drop = p_add = 0.2`` with centroid and with align registration.
  Block numbers and types still vary across families (3-7 blocks of random types).
- The finished structure is moved so that the mean of its block centroids lies within
  ``+-offset`` units of the workspace centre, and kept inside the grid.

Everything is drawn from ``numpy.random.default_rng`` seeded by ``(seed, size)``, so a set is
reproducible from its parameters alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from service.artgrid import ObjectTuple
from service.perception.catalog import Catalog
from service.perception.grid import render
from service.perception.objects import SceneObject
from service.simulation.geometry import contact_distance, distance, overlap_area

__all__ = [
    "PAPER_FAMILIES",
    "PAPER_SIZES",
    "Family",
    "GeneratorConfig",
    "Part",
    "Structure",
    "StructureSet",
    "contact_report",
    "generate_set",
]

#: The set sizes of the paper's four simulation series.
PAPER_SIZES: tuple[int, ...] = (22, 45, 73, 111)
#: Families per set size: the paper's Ga1 counts with CCS (Table 2: 5, 5, 6, 7), where the
#: counts are stable from run to run and so best reflect the number of distinct shapes.
PAPER_FAMILIES: dict[int, int] = {22: 5, 45: 5, 73: 6, 111: 7}

_TYPES: tuple[int, ...] = (100, 101, 102, 103)
_SYMMETRY: dict[int, float] = {100: 90.0, 101: 180.0, 102: 360.0, 103: 120.0}
#: Largest overlap area (square units) that still counts as touching; the bisection leaves far less.
OVERLAP_TOLERANCE = 0.05
#: Largest boundary gap (units) between a block and the block it was attached to.
CONTACT_TOLERANCE = 0.05


@dataclass(frozen=True)
class GeneratorConfig:
    """Parameters of the structure generator.

    Parameters
    ----------
    min_objects, max_objects : int
        Number of blocks of a family template.
    scale_range : float
        Largest relative deviation of any block's scale from 1 (the paper's +-15 %).
    scale_jitter : float
        Largest relative change of a block's scale from its template scale in a member.
    angle_jitter : float
        Largest change, in degrees, of a block's attachment direction and of its orientation.
    p_drop, p_add : float
        Probability that a member leaves out one leaf block / gains one random block.
    offset : float
        Largest distance (units, per axis) of a structure's centre from the workspace centre.
    related : float
        Probability that a family (after the first) is derived from an earlier one, namely that
        family's template plus one random block, instead of being drawn afresh; related families
        are what makes categories compete.
    size : int
        Grid side in workspace units.
    margin : float
        Smallest distance of any block vertex from the grid border.
    """

    min_objects: int = 3
    max_objects: int = 7
    scale_range: float = 0.15
    scale_jitter: float = 0.08
    angle_jitter: float = 8.0
    p_drop: float = 0.0
    p_add: float = 0.0
    offset: float = 15.0
    related: float = 0.0
    size: int = 200
    margin: float = 2.0


@dataclass(frozen=True)
class Part:
    """One block of a family template: how it attaches to the structure."""

    type: int
    parent: int  # index of the part it touches; -1 for the first block
    direction: float  # degrees, from the parent's centroid toward this block (image convention)
    rotation: float  # degrees counter-clockwise
    scale: float


@dataclass(frozen=True)
class Family:
    """A template layout; its members are jittered re-placements of its parts."""

    id: int
    parts: tuple[Part, ...]


@dataclass(frozen=True)
class Structure:
    """One input structure: its blocks, the family it was drawn from and its rendered grid."""

    family: int
    objects: tuple[SceneObject, ...]
    parents: tuple[int, ...]  # for each block, the block it was attached to (-1 for the first)
    grid: npt.NDArray[np.float32] = field(repr=False, compare=False)
    #: For each block, the family template part it re-places (-1 for an added block): the ground truth of which
    #: blocks of two members correspond.
    parts: tuple[int, ...] = ()

    @property
    def mto(self) -> list[ObjectTuple]:
        """The blocks as ``(type, x, y, rotation)`` tuples, the form the network takes."""
        return [(o.type, o.x, o.y, o.rotation) for o in self.objects]


@dataclass(frozen=True)
class StructureSet:
    """A generated set: structures in generation order (families interleaved at random)."""

    structures: tuple[Structure, ...]
    families: tuple[Family, ...]
    seed: int

    def __len__(self) -> int:
        return len(self.structures)

    @property
    def labels(self) -> npt.NDArray[np.int64]:
        """The generating family of every structure."""
        return np.array([s.family for s in self.structures], dtype=np.int64)

    @property
    def grids(self) -> list[npt.NDArray[np.float32]]:
        return [s.grid for s in self.structures]


def _footprint(cat: Catalog, o: SceneObject) -> npt.NDArray[np.float64]:
    return cat[o.type].footprint(o.x, o.y, o.rotation, o.scale)


def _attach(
    cat: Catalog, placed: list[SceneObject], parent: int, type_: int, direction: float, rotation: float, scale: float
) -> SceneObject | None:
    """Slide a block out of ``placed[parent]`` along ``direction`` until it just touches; None if it hits another."""
    p = placed[parent]
    parent_poly = _footprint(cat, p)
    t = math.radians(direction)
    ux, uy = math.cos(t), -math.sin(t)  # y points down: a counter-clockwise angle goes up on screen

    def at(d: float) -> SceneObject:
        return SceneObject(type_, p.x + d * ux, p.y + d * uy, rotation, scale)

    d = contact_distance(_footprint(cat, at(0.0)), parent_poly, (ux, uy))
    obj = at(d)
    poly = _footprint(cat, obj)
    for i, other in enumerate(placed):
        if i != parent and overlap_area(poly, _footprint(cat, other)) > OVERLAP_TOLERANCE:
            return None
    return obj


def _place(cat: Catalog, parts: tuple[Part, ...] | list[Part]) -> list[SceneObject] | None:
    placed: list[SceneObject] = []
    for part in parts:
        if part.parent < 0:
            placed.append(SceneObject(part.type, 0.0, 0.0, part.rotation, part.scale))
            continue
        obj = _attach(cat, placed, part.parent, part.type, part.direction, part.rotation, part.scale)
        if obj is None:
            return None
        placed.append(obj)
    return placed


def _extent(cat: Catalog, objects: list[SceneObject]) -> tuple[float, float]:
    pts = np.concatenate([_footprint(cat, o) for o in objects])
    span = pts.max(axis=0) - pts.min(axis=0)
    return float(span[0]), float(span[1])


def _random_part(rng: np.random.Generator, cfg: GeneratorConfig, parent: int) -> Part:
    type_ = int(rng.choice(_TYPES))
    return Part(
        type=type_,
        parent=parent,
        direction=float(rng.uniform(0.0, 360.0)),
        rotation=float(rng.uniform(0.0, _SYMMETRY[type_])),
        scale=float(rng.uniform(1.0 - cfg.scale_range, 1.0 + cfg.scale_range)),
    )


def _family(rng: np.random.Generator, cfg: GeneratorConfig, cat: Catalog, fid: int) -> Family:
    limit = cfg.size - 2.0 * (cfg.margin + cfg.offset) - 20.0  # room left for member growth
    while True:
        n = int(rng.integers(cfg.min_objects, cfg.max_objects + 1))
        parts = [_random_part(rng, cfg, -1)]
        tries = 0
        while len(parts) < n and tries < 200:
            tries += 1
            cand = _random_part(rng, cfg, int(rng.integers(0, len(parts))))
            if _place(cat, [*parts, cand]) is not None:
                parts.append(cand)
        placed = _place(cat, parts)
        if len(parts) == n and placed is not None and max(_extent(cat, placed)) <= limit:
            return Family(fid, tuple(parts))


def _derived(rng: np.random.Generator, cfg: GeneratorConfig, cat: Catalog, fid: int, base: Family) -> Family | None:
    limit = cfg.size - 2.0 * (cfg.margin + cfg.offset) - 20.0
    for _ in range(50):
        parts = [*base.parts, _random_part(rng, cfg, int(rng.integers(0, len(base.parts))))]
        placed = _place(cat, parts)
        if placed is not None and max(_extent(cat, placed)) <= limit:
            return Family(fid, tuple(parts))
    return None


def _jitter(rng: np.random.Generator, cfg: GeneratorConfig, parts: list[Part]) -> list[Part]:
    out = []
    lo, hi = 1.0 - cfg.scale_range, 1.0 + cfg.scale_range
    for p in parts:
        a = cfg.angle_jitter
        out.append(
            Part(
                type=p.type,
                parent=p.parent,
                direction=p.direction + float(rng.uniform(-a, a)),
                rotation=p.rotation + float(rng.uniform(-a, a)),
                scale=float(np.clip(p.scale * (1.0 + rng.uniform(-cfg.scale_jitter, cfg.scale_jitter)), lo, hi)),
            )
        )
    return out


def _drop_leaf(rng: np.random.Generator, parts: list[Part]) -> tuple[list[Part], int]:
    """``parts`` without one random leaf, and the index of the leaf left out (-1: none could be)."""
    parents = {p.parent for p in parts}
    leaves = [i for i in range(1, len(parts)) if i not in parents]
    if not leaves:
        return parts, -1
    k = int(rng.choice(leaves))
    # Parents always come before their children, so indices above k shift down by one.
    return [
        Part(p.type, p.parent - (1 if p.parent > k else 0), p.direction, p.rotation, p.scale)
        for i, p in enumerate(parts)
        if i != k
    ], k


def _member(
    rng: np.random.Generator, cfg: GeneratorConfig, cat: Catalog, fam: Family
) -> tuple[list[SceneObject], list[int], list[int]]:
    """A member's blocks, each block's parent and the template part each block re-places (-1: added)."""
    base = list(fam.parts)
    for _ in range(50):
        parts = _jitter(rng, cfg, base)
        which = list(range(len(parts)))
        if len(parts) > 2 and rng.random() < cfg.p_drop:
            parts, k = _drop_leaf(rng, parts)
            if k >= 0:
                del which[k]
        if rng.random() < cfg.p_add:
            parts.append(_random_part(rng, cfg, int(rng.integers(0, len(parts)))))
            which.append(-1)
        placed = _place(cat, parts)
        if placed is not None and _fits(cat, cfg, placed):
            return placed, [p.parent for p in parts], which
    # The template itself always places; its small extent is checked when the family is drawn.
    placed = _place(cat, base)
    assert placed is not None
    return placed, [p.parent for p in base], list(range(len(base)))


def _fits(cat: Catalog, cfg: GeneratorConfig, objects: list[SceneObject]) -> bool:
    w, h = _extent(cat, objects)
    return max(w, h) <= cfg.size - 2.0 * cfg.margin


def _position(
    rng: np.random.Generator, cfg: GeneratorConfig, cat: Catalog, objects: list[SceneObject]
) -> list[SceneObject]:
    cx = float(np.mean([o.x for o in objects]))
    cy = float(np.mean([o.y for o in objects]))
    tx = cfg.size / 2.0 + float(rng.uniform(-cfg.offset, cfg.offset)) - cx
    ty = cfg.size / 2.0 + float(rng.uniform(-cfg.offset, cfg.offset)) - cy
    pts = np.concatenate([_footprint(cat, o) for o in objects]) + np.array([tx, ty])
    lo, hi = cfg.margin, cfg.size - cfg.margin
    # Pull the structure back inside the grid if the random offset pushed a corner out.
    tx += max(0.0, lo - float(pts[:, 0].min())) - max(0.0, float(pts[:, 0].max()) - hi)
    ty += max(0.0, lo - float(pts[:, 1].min())) - max(0.0, float(pts[:, 1].max()) - hi)
    return [SceneObject(o.type, o.x + tx, o.y + ty, o.rotation, o.scale) for o in objects]


def generate_set(
    n_structures: int,
    n_families: int | None = None,
    seed: int = 0,
    config: GeneratorConfig | None = None,
    catalog: Catalog | None = None,
) -> StructureSet:
    """Draw a set of ``n_structures`` structures from ``n_families`` random families.

    Parameters
    ----------
    n_structures : int
        Number of structures (>= 1).
    n_families : int, optional
        Number of families; defaults to :data:`PAPER_FAMILIES` for the paper's sizes, else
        about one family per 14 structures (at least 1).
    seed : int
        Base seed; the set is drawn from ``default_rng((seed, n_structures))``.
    config : GeneratorConfig, optional
        Generator parameters.
    catalog : Catalog, optional
        Block footprints; defaults to :meth:`Catalog.default`.

    Returns
    -------
    StructureSet
        Families are as equal in size as the count allows and interleaved in random order.

    Examples
    --------
    >>> s = generate_set(12, n_families=3, seed=1)
    >>> len(s), sorted(set(s.labels.tolist()))
    (12, [0, 1, 2])
    """
    if n_structures < 1:
        raise ValueError(f"n_structures must be >= 1, got {n_structures}")
    cfg = config or GeneratorConfig()
    if not 1 <= cfg.min_objects <= cfg.max_objects:
        raise ValueError("need 1 <= min_objects <= max_objects")
    cat = catalog or Catalog.default()
    if n_families is None:
        n_families = PAPER_FAMILIES.get(n_structures, max(1, round(n_structures / 14)))
    if not 1 <= n_families <= n_structures:
        raise ValueError(f"n_families must be in [1, n_structures], got {n_families}")
    rng = np.random.default_rng((seed, n_structures))
    drawn: list[Family] = []
    for fid in range(n_families):
        fam = None
        if cfg.related > 0 and drawn and rng.random() < cfg.related:
            fam = _derived(rng, cfg, cat, fid, drawn[int(rng.integers(0, len(drawn)))])
        drawn.append(fam or _family(rng, cfg, cat, fid))
    families = tuple(drawn)
    labels = np.arange(n_structures) % n_families
    rng.shuffle(labels)
    structures = []
    for f in labels:
        objects, parents, which = _member(rng, cfg, cat, families[int(f)])
        objects = _position(rng, cfg, cat, objects)
        grid = render(objects, size=cfg.size, catalog=cat)
        structures.append(Structure(int(f), tuple(objects), tuple(parents), grid, tuple(which)))
    return StructureSet(tuple(structures), families, seed)


def contact_report(structure: Structure, catalog: Catalog | None = None) -> tuple[float, float, bool]:
    """Largest pairwise overlap area, largest gap to the attached block, and whether all blocks connect.

    Connection is judged by contact (boundary distance <= :data:`CONTACT_TOLERANCE`) between any
    two blocks, independent of how the generator attached them.
    """
    cat = catalog or Catalog.default()
    polys = [_footprint(cat, o) for o in structure.objects]
    n = len(polys)
    worst_overlap = 0.0
    touching = np.zeros((n, n), dtype=bool)
    for i in range(n):
        for j in range(i + 1, n):
            worst_overlap = max(worst_overlap, overlap_area(polys[i], polys[j]))
            touching[i, j] = touching[j, i] = distance(polys[i], polys[j]) <= CONTACT_TOLERANCE
    worst_gap = 0.0
    for i, p in enumerate(structure.parents):
        if p >= 0:
            worst_gap = max(worst_gap, distance(polys[i], polys[p]))
    seen = {0}
    frontier = [0]
    while frontier:
        i = frontier.pop()
        for j in np.flatnonzero(touching[i]).tolist():
            if j not in seen:
                seen.add(j)
                frontier.append(j)
    return worst_overlap, worst_gap, len(seen) == n
