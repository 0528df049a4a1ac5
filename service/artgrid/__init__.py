"""ARTgrid: a two-level Adaptive Resonance Theory network for 2-D spatial structures of objects.

A pure library (numpy, scipy, opencv; numba compiles the search kernels). Start with :class:`ARTgrid` and
:class:`ARTgridConfig`::

    from service.artgrid import ARTgrid, ARTgridConfig
    net = ARTgrid(ARTgridConfig())
    result = net.learn(grid, objects=[(100, 90.0, 100.0, 0.0)], sequence=[0])
"""

from .ccs import cluster_centres, dissimilarity
from .config import ARTgridConfig, LevelConfig
from .fuzzy_art import FuzzyART
from .inputs import InputObjects, ObjectTuple, Posed
from .mto import MTOEntry
from .network import ARTgrid
from .ras import elasticity, mtoc
from .resonance import resonance
from .results import ARTgridResult, Candidate, CategoryView, LevelResult
from .shadow import shadow_transform

__all__ = [
    "ARTgrid",
    "ARTgridConfig",
    "ARTgridResult",
    "Candidate",
    "CategoryView",
    "FuzzyART",
    "InputObjects",
    "LevelConfig",
    "LevelResult",
    "MTOEntry",
    "ObjectTuple",
    "Posed",
    "cluster_centres",
    "dissimilarity",
    "elasticity",
    "mtoc",
    "resonance",
    "shadow_transform",
]
