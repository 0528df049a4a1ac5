"""Checkpoint archives: LZ4 frames of the arrays, old stored and deflated ones still read, crafted ones refused.

A checkpoint is the ``.npz``-style archive of :mod:`service.store.snapshot`, its arrays now stored as LZ4 frames
(``CHECKPOINT_COMPRESSION``); :func:`decode` reads stored, deflated and LZ4 members alike, with the same checks:
declared sizes before anything is inflated, never more inflated than a member declares, every ``.npy`` header
against its bytes.
"""

from __future__ import annotations

import io
import json
import struct
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import lz4.frame
import numpy as np
import pytest
import xxhash

from service.artgrid import ARTgrid, ARTgridConfig
from service.core.replay import load, same_state
from service.store import SnapshotError, SQLiteStore, decode, encode
from service.store.snapshot import MAX_STATE_BYTES

from .checkpoint_kit import CATALOG, fill, members, replayed


@pytest.mark.parametrize(("compress", "method"), [(False, zipfile.ZIP_STORED), (1, zipfile.ZIP_DEFLATED)],
                         ids=["stored", "deflated"])
def test_an_old_checkpoint_still_loads(tmp_path: Path, compress: int, method: int) -> None:
    # Checkpoints were written with stored members, then deflated at level 1, before they were LZ4 frames.
    store = SQLiteStore(tmp_path)
    try:
        net, ids = fill(store, "a", 5)
        old = encode(replayed(store, "a", upto=ids[2]).state_dict(), compress=compress)
        assert members(old) == {method}
        store.write_checkpoint("a", ids[2], 3, old)
        loaded, events, last = load(store, "a", ARTgridConfig().to_dict(), CATALOG)
        assert (events, last) == (5, ids[-1])
        assert same_state(loaded.state_dict(), net.state_dict())
    finally:
        store.close()


def _learned(tmp_path: Path, events: int) -> ARTgrid:
    """The network of a cell that learned ``events`` events (in a store at ``tmp_path``, closed again)."""
    store = SQLiteStore(tmp_path)
    try:
        return fill(store, "a", events)[0]
    finally:
        store.close()


def test_compressed_and_stored_archives_hold_the_same_state(tmp_path: Path) -> None:
    state = _learned(tmp_path, 6).state_dict()
    blobs = {level: encode(state, {"x": level}, compress=level) for level in (False, True, 1, 9, "lz4")}
    assert members(blobs[False]) == {zipfile.ZIP_STORED}
    assert all(members(blobs[level]) == {zipfile.ZIP_DEFLATED} for level in (True, 1, 9))
    with zipfile.ZipFile(io.BytesIO(blobs["lz4"])) as zf:
        names = zf.namelist()
    assert members(blobs["lz4"]) == {zipfile.ZIP_STORED} and "__meta__.npy" in names
    assert all(n.endswith(".npy.lz4") for n in names if n != "__meta__.npy") and len(names) > 10
    assert len(blobs[1]) < len(blobs[False]) / 5 and len(blobs["lz4"]) < len(blobs[False]) / 5
    for level, blob in blobs.items():
        snap = decode(blob)
        assert same_state(snap.state, state) and snap.extra == {"x": level}
    with pytest.raises(ValueError, match="level 10"):
        encode(state, compress=10)
    with pytest.raises(ValueError, match="'zstd' is not one of"):
        encode(state, compress="zstd")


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


def _meta(arrays: dict[str, str], **more: Any) -> bytes:
    text = json.dumps({"format": "artgrid-state", "version": 1, "arrays": arrays, "state": {}, **more}).encode()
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


# -- crafted LZ4 members -----------------------------------------------------------------------------------------


def _stored(members: dict[str, bytes], method: int = zipfile.ZIP_STORED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=method) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


def _xxh32(data: bytes) -> int:
    """XXH32 (seed 0) of fewer than 16 bytes: what an LZ4 frame's header checksum is taken from."""
    p1, p2, p3, p4, p5, mask = 2654435761, 2246822519, 3266489917, 668265263, 374761393, 0xFFFFFFFF
    h = (p5 + len(data)) & mask
    for i in range(0, len(data) - len(data) % 4, 4):
        h = (h + int.from_bytes(data[i : i + 4], "little") * p3) & mask
        h = (((h << 17) | (h >> 15)) & mask) * p4 & mask
    for b in data[len(data) - len(data) % 4 :]:
        h = (h + b * p5) & mask
        h = (((h << 11) | (h >> 21)) & mask) * p1 & mask
    h ^= h >> 15
    h = h * p2 & mask
    h ^= h >> 13
    h = h * p3 & mask
    return h ^ (h >> 16)


def _claiming(frame: bytes, size: int) -> bytes:
    """``frame`` (an LZ4 frame declaring its content size) with its header declaring ``size`` instead, the header's
    checksum made to match, so only the content itself can show the lie."""
    header = bytearray(frame[:15])
    header[6:14] = struct.pack("<Q", size)
    header[14] = (_xxh32(bytes(header[4:14])) >> 8) & 0xFF
    return bytes(header) + frame[15:]


def test_a_well_made_crafted_lz4_archive_reads() -> None:
    # The helpers below craft archives the way encode writes them: this one is honest and reads.
    frame = lz4.frame.compress(_npy(np.arange(10, dtype=np.float32)), content_checksum=True)
    assert _claiming(frame, len(_npy(np.arange(10, dtype=np.float32)))) == frame
    snap = decode(_stored({"__meta__.npy": _meta({"a0": "w"}), "a0.npy.lz4": frame}))
    assert snap.state["w"].tolist() == list(range(10))


def test_an_lz4_member_declaring_a_huge_size_is_refused_before_anything_is_inflated() -> None:
    frame = _claiming(lz4.frame.compress(_npy(np.zeros(10, np.float32)), content_checksum=True), 1 << 40)
    blob = _stored({"__meta__.npy": _meta({"a0": "w"}), "a0.npy.lz4": frame})
    meta = len(_meta({"a0": "w"}))
    with pytest.raises(SnapshotError, match=f"inflates to {(1 << 40) + meta} bytes, more than the limit"):
        decode(blob)


def test_an_lz4_bomb_is_refused_and_inflates_no_more_than_it_declares() -> None:
    # 64 MB of zeros after a 10-float array, the frame's header claiming just the array's bytes.
    small = _npy(np.zeros(10, np.float32))
    frame = _claiming(lz4.frame.compress(small + b"\0" * (64 << 20), content_checksum=True), len(small))
    blob = _stored({"__meta__.npy": _meta({"a0": "w"}), "a0.npy.lz4": frame})
    assert len(blob) < 1 << 20
    with pytest.raises(SnapshotError, match=f"inflates past the {len(small)} bytes it declares"):
        decode(blob)


def test_lz4_members_that_are_not_what_they_claim_are_refused() -> None:
    array = _npy(np.zeros(10, np.float32))
    frame = lz4.frame.compress(array, content_checksum=True)
    meta = _meta({"a0": "w"})
    unsized = lz4.frame.compress(array, content_checksum=True, store_size=False)
    with pytest.raises(SnapshotError, match="an LZ4 frame that does not declare its size"):
        decode(_stored({"__meta__.npy": meta, "a0.npy.lz4": unsized}))
    with pytest.raises(SnapshotError, match="is not an LZ4 frame"):
        decode(_stored({"__meta__.npy": meta, "a0.npy.lz4": array}))
    with pytest.raises(SnapshotError, match="only stored and deflated members \\(LZ4 frames stored\\)"):
        decode(_stored({"__meta__.npy": meta, "a0.npy.lz4": frame}, zipfile.ZIP_DEFLATED))
    with pytest.raises(SnapshotError, match=r"unexpected member '__meta__\.npy\.lz4'"):
        decode(_stored({"__meta__.npy.lz4": lz4.frame.compress(meta)}))
    # A frame whose content was changed after it was written fails its content checksum.
    bad = bytearray(frame)
    bad[len(bad) // 2] ^= 0xFF
    with pytest.raises(SnapshotError, match="unreadable member"):
        decode(_stored({"__meta__.npy": meta, "a0.npy.lz4": bytes(bad)}))
    # A header that promises more than the frame declares is refused from the header alone.
    short = lz4.frame.compress(array[:-40], content_checksum=True)
    with pytest.raises(SnapshotError, match=r"declares shape \(10,\) of float32 \(40 bytes\) but holds 0 bytes"):
        decode(_stored({"__meta__.npy": meta, "a0.npy.lz4": short}))


def _json_member(blob: bytes) -> dict[str, Any]:
    with zipfile.ZipFile(io.BytesIO(blob)) as zf:
        raw = np.lib.format.read_array(io.BytesIO(zf.read("__meta__.npy")))
    return dict(json.loads(raw.tobytes()))


def test_a_checkpoint_checksums_each_frame_s_content_in_its_json_member(tmp_path: Path) -> None:
    state = _learned(tmp_path, 4).state_dict()
    blob = encode(state, {"x": 1}, compress="lz4")
    meta = _json_member(blob)
    with zipfile.ZipFile(io.BytesIO(blob)) as zf:
        frames = {n[: -len(".npy.lz4")]: zf.read(n) for n in zf.namelist() if n.endswith(".npy.lz4")}
    # Each frame's checksum is XXH3-64 of the .npy bytes it holds, and the frames carry none of their own.
    assert set(meta["checksums"]) == set(frames) == set(meta["arrays"])
    for name, frame in frames.items():
        assert not lz4.frame.get_frame_info(frame)["content_checksum"]
        assert meta["checksums"][name] == "xxh3-64:" + xxhash.xxh3_64_hexdigest(lz4.frame.decompress(frame))
    snap = decode(blob)
    assert snap.extra == {"x": 1}
    assert same_state(snap.state, state)


def _with_frame(blob: bytes, name: str, frame: bytes) -> bytes:
    """``blob`` (stored members) with member ``name`` replaced by ``frame``: a valid zip, each CRC-32 right."""
    with zipfile.ZipFile(io.BytesIO(blob)) as zf:
        members = {n: (frame if n == name else zf.read(n)) for n in zf.namelist()}
    return _stored(members)


def test_a_frame_whose_content_changed_after_it_was_written_is_refused_by_name() -> None:
    state = {"w": np.arange(64, dtype=np.float32), "b": np.ones(3, np.float64)}
    blob = encode(state, compress="lz4")
    assert same_state(decode(blob).state, state)
    # The same bytes with one weight changed, compressed afresh: the frame and the zip's CRC-32 are sound, so only
    # the checksum of the content shows it.
    changed = bytearray(_npy(state["w"]))
    changed[-4:] = np.float32(0.5).tobytes()
    bad = _with_frame(blob, "a0.npy.lz4", lz4.frame.compress(bytes(changed)))
    with pytest.raises(SnapshotError, match=r"member 'a0\.npy\.lz4' does not match its checksum"):
        decode(bad)


def test_a_frame_with_no_checksum_of_its_content_is_refused() -> None:
    frame = lz4.frame.compress(_npy(np.arange(10, dtype=np.float32)))  # neither its own checksum nor one beside it
    with pytest.raises(SnapshotError, match=r"member 'a0\.npy\.lz4' carries no checksum of its content"):
        decode(_stored({"__meta__.npy": _meta({"a0": "w"}), "a0.npy.lz4": frame}))
    right = "xxh3-64:" + xxhash.xxh3_64_hexdigest(_npy(np.arange(10, dtype=np.float32)))
    snap = decode(_stored({"__meta__.npy": _meta({"a0": "w"}, checksums={"a0": right}), "a0.npy.lz4": frame}))
    assert snap.state["w"].tolist() == list(range(10)) and snap.extra == {}


@pytest.mark.parametrize("checksums", [
    ["xxh3-64:0000000000000000"], {"a0": "md5:0000000000000000"}, {"a0": "xxh3-64:00"}, {"a0": 7},
    {"a1": "xxh3-64:0000000000000000"},
], ids=["not-a-mapping", "another-hash", "short", "not-text", "no-such-member"])
def test_checksums_that_are_not_xxh3_of_lz4_members_are_refused(checksums: object) -> None:
    frame = lz4.frame.compress(_npy(np.arange(10, dtype=np.float32)), content_checksum=True)
    with pytest.raises(SnapshotError, match="checksums are not an XXH3-64 checksum"):
        decode(_stored({"__meta__.npy": _meta({"a0": "w"}, checksums=checksums), "a0.npy.lz4": frame}))
