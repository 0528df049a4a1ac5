"""Cells, their configuration and their learned categories."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, Strict

from schemas._types import CategoryId, CellName, StrictBool, StrictReal, StrictUnit
from schemas.objects import AssemblyStep, MTOObject


class LevelParams(BaseModel):
    """Parameters of one ARTgrid level; any field left out takes the network's default.

    Numbers arrive as numbers: ``"0.5"`` or ``true`` for a number (or ``1`` for a flag) is refused, not coerced.
    """

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"vigilance": 0.81, "beta": 0.08}]})

    vigilance: StrictUnit | None = None
    beta: StrictUnit | None = None
    law: Literal["proportional", "fuzzy"] | None = None
    shadow_alpha: StrictUnit | None = None
    shadow_lmax: Annotated[int, Strict()] | None = Field(default=None, ge=1, le=64)
    shadow_k: Annotated[int, Strict(), Field(ge=1, le=2)] | None = None
    ras_weights: tuple[StrictReal, StrictReal, StrictReal, StrictReal] | None = None
    ras_limit: StrictUnit | None = None
    d_min: StrictReal | None = Field(default=None, ge=0.0, le=1000.0)
    d_max: StrictReal | None = Field(default=None, ge=0.0, le=1000.0)


class CellConfig(BaseModel):
    """A cell's network configuration (what `POST /cells/{cell}` takes). Omitted fields take defaults."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"ga1": {"vigilance": 0.58}, "ga2": {"vigilance": 0.81}}]},
    )

    ga1: LevelParams | None = None
    ga2: LevelParams | None = None
    registration: Literal["align", "centroid", "none"] | StrictBool | None = Field(
        default=None,
        description=(
            "How inputs are translated before matching: 'align' (default for new cells: the centroid as first "
            "guess, then the shift within align_window that maximises resonance with each candidate), 'centroid' "
            "(the objects' centroid to the grid centre), 'none'. true/false mean 'centroid'/'none'."
        ),
    )
    align_window: Annotated[int, Strict()] | None = Field(
        default=None, ge=0, le=48, description="Largest alignment shift in units per axis; 0 = centroid behaviour."
    )
    align_policy: Annotated[int, Strict()] | None = Field(
        default=None, ge=1, le=1000,
        description=(
            "Version of the align rules (default for new cells: the newest this build knows); a stored cell keeps "
            "the version it learned with, so it replays the same. A version the service does not know is refused."
        ),
    )
    flat: StrictBool | None = None
    choice: Literal["score", "fuzzy"] | None = None


class CellInfo(BaseModel):
    """A cell as listed by `GET /cells`."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "name": "cell-1",
                    "ga1_categories": 2,
                    "ga2_categories": 5,
                    "observations": 45,
                    "config": {"ga1": {"vigilance": 0.58}},
                    "owner": None,
                }
            ]
        },
    )

    name: CellName
    ga1_categories: int = Field(ge=0)
    ga2_categories: int = Field(ge=0)
    observations: int = Field(ge=0)
    config: dict[str, object] = Field(default_factory=dict)
    owner: str | None = Field(default=None, max_length=128)


class CategoryInfo(BaseModel):
    """One learned category: its place in the Ga1 -> Ga2 tree, how often it won, its MTO and sequence."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "id": 1,
                    "level": 2,
                    "parent": 0,
                    "children": [],
                    "count": 7,
                    "mto": [],
                    "assembly_sequence": [],
                    "prototype_url": "/cells/cell-1/categories/1/prototype.png",
                }
            ]
        },
    )

    id: CategoryId
    level: Literal[1, 2]
    parent: CategoryId | None
    children: list[CategoryId] = Field(default_factory=list)
    count: int = Field(ge=0, description="Learning events that resonated with it, its creation included.")
    mto: list[MTOObject] = Field(default_factory=list)
    assembly_sequence: list[AssemblyStep] = Field(
        default_factory=list, description="Stored sequence (Ga2 only), registered frame (x_obs = x)."
    )
    prototype_url: str = Field(max_length=300)


class Ga1Node(BaseModel):
    """A Ga1 category with its Ga2 children."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "category": {"id": 0, "level": 1, "parent": None, "count": 3, "prototype_url": "/p.png"},
                    "children": [{"id": 1, "level": 2, "parent": 0, "count": 3, "prototype_url": "/q.png"}],
                }
            ]
        },
    )

    category: CategoryInfo
    children: list[CategoryInfo]


class CategoryTree(BaseModel):
    """`GET /cells/{cell}/categories`: the whole memory of a cell as a Ga1 -> Ga2 tree."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"cell": "cell-1", "ga1_count": 0, "ga2_count": 0, "tree": []}]},
    )

    cell: CellName
    ga1_count: int = Field(ge=0)
    ga2_count: int = Field(ge=0)
    tree: list[Ga1Node]
