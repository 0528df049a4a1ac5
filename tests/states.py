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
