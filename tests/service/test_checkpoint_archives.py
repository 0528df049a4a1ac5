"""Checkpoint archives: deflated at a fast level, old stored ones still read, crafted ones refused clearly.

A checkpoint is the ``.npz`` archive of :mod:`service.store.snapshot`, its members now deflated
(``CHECKPOINT_LEVEL``); :func:`decode` reads stored and deflated members alike, with the same checks: declared
sizes before anything is inflated, never more inflated than a member declares, every ``.npy`` header against its
bytes.
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from service.artgrid import ARTgridConfig
from service.core.replay import load, same_state
from service.store import SnapshotError, SQLiteStore, decode, encode
from service.store.snapshot import MAX_STATE_BYTES

from .checkpoint_kit import CATALOG, fill, members, replayed


def test_an_old_uncompressed_checkpoint_still_loads(tmp_path: Path) -> None:
    store = SQLiteStore(tmp_path)
    try:
        net, ids = fill(store, "a", 5)
        old = encode(replayed(store, "a", upto=ids[2]).state_dict())  # stored members, as checkpoints were
        assert members(old) == {zipfile.ZIP_STORED}
        store.write_checkpoint("a", ids[2], 3, old)
        loaded, events, last = load(store, "a", ARTgridConfig().to_dict(), CATALOG)
        assert (events, last) == (5, ids[-1])
        assert same_state(loaded.state_dict(), net.state_dict())
    finally:
        store.close()


def test_compressed_and_stored_archives_hold_the_same_state(tmp_path: Path) -> None:
    store = SQLiteStore(tmp_path)
    try:
        net, _ = fill(store, "a", 6)
    finally:
        store.close()
    state = net.state_dict()
    blobs = {level: encode(state, {"x": level}, compress=level) for level in (False, True, 1, 9)}
    assert members(blobs[False]) == {zipfile.ZIP_STORED}
    assert all(members(blobs[level]) == {zipfile.ZIP_DEFLATED} for level in (True, 1, 9))
    assert len(blobs[1]) < len(blobs[False]) / 5
    for level, blob in blobs.items():
        snap = decode(blob)
        assert same_state(snap.state, state) and snap.extra == {"x": level}
    with pytest.raises(ValueError, match="level 10"):
        encode(state, compress=10)


# -- crafted archives --------------------------------------------------------------------------------------------


def _archive(members: dict[str, bytes], patch: Callable[[zipfile.ZipInfo], None] | None = None) -> bytes:
    """A deflated zip of ``members`` (name -> bytes); ``patch`` changes each member's directory entry before the
    directory is written (what the archive then claims)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=9) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
        if patch is not None:
            for info in zf.infolist():
                patch(info)
    return buf.getvalue()


def _npy(array: np.ndarray[Any, Any]) -> bytes:
    f = io.BytesIO()
    np.lib.format.write_array(f, array, allow_pickle=False)
    return f.getvalue()


def _meta(arrays: dict[str, str]) -> bytes:
    text = json.dumps({"format": "artgrid-state", "version": 1, "arrays": arrays, "state": {}}).encode()
    return _npy(np.frombuffer(text, dtype=np.uint8))


def test_a_member_declaring_a_huge_size_is_refused_before_anything_is_inflated() -> None:
    members = {"__meta__.npy": _meta({"a0": "w"}), "a0.npy": _npy(np.zeros(10, np.float32))}

    def huge(info: zipfile.ZipInfo) -> None:
        if info.filename == "a0.npy":
            info.file_size = 1 << 40

    with pytest.raises(SnapshotError, match=f"inflates to {(1 << 40) + len(members['__meta__.npy'])} bytes, more than"
                                            f" the limit of {MAX_STATE_BYTES}"):
        decode(_archive(members, huge))


def test_a_zip_bomb_is_refused_and_inflates_no_more_than_it_declares() -> None:
    # 64 MB of zeros deflate to 64 KB; the directory claims the bytes of a 10-float array, its header to match.
    bomb = _npy(np.zeros(10, np.float32)) + b"\0" * (64 << 20)
    members = {"__meta__.npy": _meta({"a0": "w"}), "a0.npy": bomb}
    declared = len(_npy(np.zeros(10, np.float32)))

    def small(info: zipfile.ZipInfo) -> None:
        if info.filename == "a0.npy":
            info.file_size = declared

    blob = _archive(members, small)
    assert len(blob) < 1 << 20
    with pytest.raises(SnapshotError, match=r"unreadable member.*CRC"):
        decode(blob)
    # And a member whose header promises more than it declares is refused from the header alone.
    lying = {"__meta__.npy": _meta({"a0": "w"}), "a0.npy": _npy(np.zeros(10, np.float32))[:-40]}
    with pytest.raises(SnapshotError, match=r"declares shape \(10,\) of float32 \(40 bytes\) but holds 0 bytes"):
        decode(_archive(lying))


def test_a_member_compressed_another_way_is_refused() -> None:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_LZMA) as zf:
        zf.writestr("__meta__.npy", _meta({}))
    with pytest.raises(SnapshotError, match="compression method 14; only stored and deflated"):
        decode(buf.getvalue())
