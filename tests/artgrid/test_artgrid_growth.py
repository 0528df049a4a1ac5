"""A level's weights grow in place: doubling the capacity moves the weights' mapping instead of copying every filled
row into fresh memory, keeps every row, and falls back to a copy where the mapping cannot move."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from states import assert_same_network

from service.artgrid import ARTgrid, ARTgridConfig
from service.artgrid import level as level_module
from service.artgrid.level import Level, _mapping_of, _moves_whole_huge_pages
from service.artgrid.mto import MTO

SHAPE = (16, 16)


def _grid(k: int, shape: tuple[int, int] = SHAPE) -> np.ndarray:
    grid = np.zeros(shape, np.float32)
    grid[k % shape[0], (k * 7) % shape[1]] = 1.0
    grid[(k // shape[0]) % shape[0], 0] = 0.5
    return grid


def _add(lv: Level, k: int) -> None:
    lv.add(k, _grid(k, lv.shape), MTO(np.array([100]), np.array([[1.0, 2.0, 0.0]]), np.array([1.0])), -1, None)


def _assert_rows(lv: Level, n: int) -> None:
    for k in range(n):
        assert np.array_equal(lv.weights[k], _grid(k, lv.shape)), k
    assert not lv.weights[n:].any()


def test_growing_a_level_moves_its_weights_instead_of_copying_them() -> None:
    if not _moves_whole_huge_pages():
        pytest.skip("this kernel does not place mappings on huge-page boundaries: growth copies (tested below)")
    lv = Level(SHAPE)
    for k in range(8):
        _add(lv, k)
    mapping = _mapping_of(lv.weights)
    assert mapping is not None
    for k in range(8, 40):  # three doublings: 8 -> 16 -> 32 -> 64
        _add(lv, k)
        assert _mapping_of(lv.weights) is mapping, k
    assert lv.weights.shape == (64, *SHAPE)
    _assert_rows(lv, 40)


def test_a_view_held_elsewhere_makes_growth_copy_and_the_view_stays_valid() -> None:
    lv = Level(SHAPE)
    for k in range(8):
        _add(lv, k)
    held = lv.weights[2]  # e.g. a caller still reading a prototype: the mapping must not move under it
    before = _mapping_of(lv.weights)
    _add(lv, 8)
    assert _mapping_of(lv.weights) is not None and _mapping_of(lv.weights) is not before
    assert np.array_equal(held, _grid(2)) and not np.shares_memory(held, lv.weights)
    _assert_rows(lv, 9)
    del held
    if _moves_whole_huge_pages():  # nothing holds a view any more: the next doubling is in place again
        mine = _mapping_of(lv.weights)
        for k in range(9, 17):
            _add(lv, k)
        assert _mapping_of(lv.weights) is mine
        _assert_rows(lv, 17)


def test_where_a_moved_mapping_would_lose_its_huge_pages_growth_copies(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(level_module, "_moves_whole_huge_pages", lambda: False)
    lv = Level(SHAPE)
    for k in range(8):
        _add(lv, k)
    before = _mapping_of(lv.weights)
    _add(lv, 8)
    assert _mapping_of(lv.weights) is not None and _mapping_of(lv.weights) is not before
    _assert_rows(lv, 9)


def test_large_weights_stay_on_huge_page_boundaries_as_they_grow() -> None:
    # A mapping of whole huge pages, placed on a boundary, moves with its huge pages (a misaligned one would have
    # them split into small pages, which slows the search).
    if not _moves_whole_huge_pages():
        pytest.skip("this kernel does not place mappings on huge-page boundaries")
    shape = (200, 200)
    lv = Level(shape)
    for k in range(40):  # 64 rows of 160 kB: 10 MB
        _add(lv, k)
        if lv.weights.nbytes >= level_module._HUGE_FROM:
            assert lv.weights.ctypes.data % level_module._HUGE_PAGE == 0, k
    _assert_rows(lv, 40)


@pytest.mark.parametrize("moves", [True, False])
def test_a_levelled_copy_grows_its_weights_in_place_and_equals_the_learner(
    moves: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    # ``moves=False``: a kernel where growth copies; the follower grows by copy as well.
    if moves and not _moves_whole_huge_pages():
        pytest.skip("this kernel does not place mappings on huge-page boundaries")
    monkeypatch.setattr(level_module, "_moves_whole_huge_pages", lambda: moves)
    cfg = ARTgridConfig(shape=SHAPE).with_overrides({"registration": "none", "rho1": 0.99, "rho2": 0.99})
    learner = ARTgrid(cfg)
    follower = learner.copy()
    mapping = _mapping_of(follower._ga2.weights)
    assert mapping is not None
    changed: list[int] = []
    for k in range(20):  # distinct inputs: a new category on each level every time, past two doublings
        objs = [(100, float(k % 13) + 1.5, float(k // 13) + 1.5, 0.0)]
        changed += ARTgrid.changed_by(learner.learn(_grid(k), objs))
    assert learner.n_ga2 == 20
    follower.level_with(learner, changed)
    assert_same_network(follower, learner)
    assert (_mapping_of(follower._ga2.weights) is mapping) == moves


_OUT_OF_ADDRESS_SPACE = """
import resource, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from service.artgrid.level import Level
from service.artgrid.mto import MTO

def add(lv, k):
    grid = np.zeros((200, 200), np.float32)
    grid[k, k] = 1.0
    lv.add(k, grid, MTO(np.array([100]), np.array([[1.0, 2.0, 0.0]]), np.array([1.0])), -1, None)

def intact(lv, n):
    return all(lv.weights[k, k, k] == 1.0 and lv.weights[k].sum() == 1.0 for k in range(n)) and not lv.weights[n:].any()

lv = Level((200, 200))
for k in range(32):
    add(lv, k)
vm = next(int(line.split()[1]) * 1024 for line in open("/proc/self/status") if line.startswith("VmSize:"))
resource.setrlimit(resource.RLIMIT_AS, (vm + (1 << 20), resource.RLIM_INFINITY))
try:
    add(lv, 32)  # 32 -> 64 rows: 5 MB more than the limit leaves
except (MemoryError, OSError) as exc:
    print("refused:", type(exc).__name__)
else:
    raise SystemExit("the growth did not fail")
resource.setrlimit(resource.RLIMIT_AS, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
assert lv.size == 32 and lv.weights.shape == (32, 200, 200), (lv.size, lv.weights.shape)
assert intact(lv, 32)
add(lv, 32)  # and it grows once there is room again
assert intact(lv, 33)
print("intact")
"""


def test_a_growth_that_finds_no_address_space_leaves_the_weights_as_they_were() -> None:
    proc = subprocess.run([sys.executable, "-c", _OUT_OF_ADDRESS_SPACE, str(Path(__file__).resolve().parents[2])],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "refused:" in proc.stdout and "intact" in proc.stdout, proc.stdout
