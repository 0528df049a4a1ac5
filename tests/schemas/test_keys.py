"""Zenoh keys: every builder's key is read back by the one parser, and foreign or wildcard keys name nothing."""

from __future__ import annotations

import doctest
import importlib

import pytest
from hypothesis import given
from hypothesis import strategies as st

from schemas import keys
from schemas.keys import CellKey, OwnerKey, Topic, cell_key, owner_key, parse_key, selector
from service.bus import ownership
from service.bus.zenoh_bus import cell_of_key
from service.core import BadInput

CELLS = st.from_regex(r"\A[A-Za-z0-9][A-Za-z0-9_-]{0,63}\Z")
TEXT = st.text(st.characters(blacklist_categories=("Cs",)), max_size=40)


@pytest.mark.parametrize("name", ["schemas.keys", "schemas.errors"])
def test_docstring_examples(name: str) -> None:
    result = doctest.testmod(importlib.import_module(name))
    assert result.attempted > 0 and result.failed == 0


def test_the_keys_as_documented() -> None:
    assert cell_key("c1", Topic.OBSERVE) == "artgrid/c1/observe"
    assert cell_key("line-$*", Topic.LEARN) == "artgrid/line-$*/learn"
    assert cell_key("c1", Topic.ARM_EVENTS) == "artgrid/c1/arm/events"
    assert cell_key("c1", Topic.ARM_ABORT) == "artgrid/c1/arm/abort"
    assert selector(cell_key("c1", Topic.CATEGORIES), id=3) == "artgrid/c1/categories?id=3"
    assert keys.EVERYTHING == "artgrid/**" and keys.OWNERS_ALL == "artgrid/@owners/**"
    assert owner_key("line1-*", "host:8000", "z1") == "artgrid/@owners/line1-%2A/host%3A8000/z1"


@given(CELLS, st.sampled_from(list(Topic)))
def test_every_cell_key_parses_back(cell: str, topic: Topic) -> None:
    assert parse_key(cell_key(cell, topic)) == CellKey(cell, topic)


@given(TEXT, TEXT, TEXT)
def test_every_owner_key_parses_back(pattern: str, instance: str, zid: str) -> None:
    key = owner_key(pattern, instance, zid)
    assert key.count("/") == 4  # each part is one chunk whatever it holds
    assert parse_key(key) == OwnerKey(pattern, instance, zid)
    assert ownership.parse_owner_key(key) == OwnerKey(pattern, instance, zid)


@pytest.mark.parametrize(
    "key",
    [
        "artgrid/*/result", "artgrid/line-$*/observe", "artgrid/c1/unknown", "artgrid/c1", "artgrid",
        "other/c1/result", "artgrid/c1/arm", "artgrid/c1/observe/extra", "artgrid/@owners/a/b",
        "artgrid/-bad/result", "artgrid//result",
    ],
)
def test_keys_that_name_nothing(key: str) -> None:
    assert parse_key(key) is None


def test_the_service_refuses_a_key_without_a_cell_naming_the_form() -> None:
    assert cell_of_key("artgrid/c-7/learn") == "c-7"
    with pytest.raises(BadInput, match=r"artgrid/<cell>/<topic>"):
        cell_of_key("artgrid/*/learn")


def test_an_owner_knows_its_cells() -> None:
    owner = parse_key(owner_key("line1-*", "a", "z"))
    assert isinstance(owner, OwnerKey)
    assert owner.owns("line1-x") and not owner.owns("line2-x")
