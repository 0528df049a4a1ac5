"""Result and view records returned by :class:`~service.artgrid.network.ARTgrid`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from .mto import MTOEntry

__all__ = ["ARTgridResult", "Candidate", "CategoryView", "LevelResult"]


@dataclass(frozen=True)
class LevelResult:
    """Outcome of one level for one input.

    ``category`` is the resonating category; after a learn event that created one it is the new
    category (``created=True``, ``passed=False``, resonance/score 1 and gain 0, since a new
    category is a copy of the input). In recognize mode it is None when no candidate passed;
    ``resonance``, ``gain`` and ``score`` then describe the best candidate (0 when there was none).
    ``score`` is the adapted resonance m' = ``resonance + gain``.
    """

    category: int | None
    resonance: float
    gain: float
    score: float
    vigilance: float
    created: bool
    passed: bool


@dataclass(frozen=True)
class Candidate:
    """One ranked candidate of a level's search."""

    category: int
    resonance: float
    gain: float
    score: float
    passed: bool


@dataclass(frozen=True)
class ARTgridResult:
    """Outcome of ``learn`` or ``recognize``.

    In flat mode ``ga1`` is ``LevelResult(None, 0, 0, 0, rho1, False, False)`` with no candidates,
    and ``recognized`` is ``ga2.passed``. Poses in ``mto`` and ``assembly`` are in the registered
    frame; subtract ``offset`` to return to the observation's frame. Candidates are ranked by score; the
    level's category is not always the first of them (Fuzzy ART choice; Ga2's commitment margin with
    ``align_policy`` 2, see ``network``).
    """

    ga1: LevelResult
    ga2: LevelResult
    ga1_candidates: tuple[Candidate, ...]
    ga2_candidates: tuple[Candidate, ...]
    mto: tuple[MTOEntry, ...]
    sequence: tuple[int, ...] | None
    assembly: tuple[MTOEntry, ...]
    offset: tuple[float, float]
    recognized: bool


@dataclass(frozen=True)
class CategoryView:
    """A read-only copy of one category."""

    id: int
    level: Literal[1, 2]
    parent: int | None
    children: tuple[int, ...]
    count: int
    prototype: npt.NDArray[np.float32]
    mto: tuple[MTOEntry, ...]
    sequence: tuple[int, ...] | None
