"""The docstring examples of service.artgrid run and hold."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["alignment", "ccs", "config", "fuzzy_art", "mto", "network", "quantize", "ras", "registration", "resonance",
           "shadow"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(f"service.artgrid.{name}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0


def test_public_names() -> None:
    import service.artgrid as pkg

    assert set(pkg.__all__) >= {
        "ARTgrid", "ARTgridConfig", "LevelConfig", "ARTgridResult", "LevelResult", "Candidate", "CategoryView",
        "MTOEntry", "FuzzyART", "cluster_centres", "shadow_transform", "resonance",
    }
    assert all(hasattr(pkg, n) for n in pkg.__all__)
