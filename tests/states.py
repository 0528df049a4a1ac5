"""One check that two network memories are the same, array for array (dtype and values), used by every test
that compares a memory with its replay or with another path's."""

from __future__ import annotations

from typing import Any

import numpy as np


def assert_same_state(a: dict[str, Any], b: dict[str, Any]) -> None:
    """Fail naming the first key of two ``state_dict()``s whose array (dtype or values) or value differs."""
    assert a.keys() == b.keys()
    for key, value in a.items():
        if isinstance(value, np.ndarray):
            assert value.dtype == b[key].dtype and np.array_equal(value, b[key]), key
        else:
            assert value == b[key], key


def assert_same_network(a: Any, b: Any, where: str = "net") -> None:
    """Fail naming the first attribute (recursively: levels, lists, dicts, MTOs) where two networks differ, or
    where they share a mutable array: equal and independent, everything the search reads included (spare
    capacity, bound arrays, type columns), not only what ``state_dict()`` holds."""
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), where
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), where
        assert a.size == 0 or not np.shares_memory(a, b), f"{where} is shared"
    elif isinstance(a, list | tuple):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_network(x, y, f"{where}[{i}]")
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            assert_same_network(a[k], b[k], f"{where}[{k!r}]")
    elif hasattr(a, "__dict__") and not isinstance(a, type):
        assert type(a) is type(b), where
        assert vars(a).keys() == vars(b).keys(), where
        for k in vars(a):
            assert_same_network(getattr(a, k), getattr(b, k), f"{where}.{k}")
    else:
        assert type(a) is type(b) and a == b, where
