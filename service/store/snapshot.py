"""Network states as bytes: a numpy ``.npz`` archive with a JSON member, and never a pickle.

Layout of the archive (one format for checkpoints and exports):

- ``a0``, ``a1``, ... : the numpy arrays of ``ARTgrid.state_dict()``; their keys are listed in the JSON
  member, so any key (dots, slashes) survives the zip member naming rules;
- ``__meta__`` : a uint8 array holding UTF-8 JSON ``{"format": "artgrid-state", "version": 1,
  "arrays": {"a0": key, ...}, "state": {the JSON-able rest of the state}, ...extra}``.

Exports add ``cell``, ``config``, ``categories`` (metadata only), ``events`` and ``log`` (the observation log,
so the imported cell can itself be replayed) to the JSON member. Reading uses ``allow_pickle=False``, checks the
declared uncompressed sizes and every member's ``.npy`` header against the bytes it holds, and lets the caller
check the declared shapes against its limits, all before inflating any array, so a crafted archive can neither
run code nor exhaust memory.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "FORMAT", "MAX_MEMBERS", "MAX_META_BYTES", "MAX_STATE_BYTES", "VERSION", "Inspect", "Snapshot", "SnapshotError",
    "decode", "encode",
]

FORMAT = "artgrid-state"
VERSION = 1
#: Largest inflated size of an archive (1000 categories per level at 200 x 200 float32 is about 320 MB).
MAX_STATE_BYTES = 1 << 30
_META = "__meta__"
#: Largest JSON member (configuration, category metadata, the log): parsed JSON costs several times its text.
MAX_META_BYTES = 32 * 1024 * 1024
#: Most members an archive may have (a state has 16 arrays and the JSON member).
MAX_MEMBERS = 64


class SnapshotError(ValueError):
    """The bytes are not a usable ARTgrid state archive; the message names the problem."""


@dataclass
class Snapshot:
    """A decoded archive: the network state and the extra JSON members."""

    state: dict[str, Any]
    extra: dict[str, Any] = field(default_factory=dict)


def encode(state: Mapping[str, Any], extra: Mapping[str, Any] | None = None, *, compress: bool = False) -> bytes:
    """Write ``state`` (arrays + JSON-able values) and ``extra`` JSON into ``.npz`` bytes.

    Checkpoints are written uncompressed (speed), exports compressed (size).
    """
    arrays: dict[str, np.ndarray] = {}
    names: dict[str, str] = {}
    rest: dict[str, Any] = {}
    for key, value in state.items():
        if isinstance(value, np.ndarray):
            if value.dtype == object:
                raise SnapshotError(f"state entry {key!r} is an object array; only numeric arrays are stored")
            name = f"a{len(arrays)}"
            arrays[name] = value
            names[name] = key
        else:
            rest[key] = value
    meta: dict[str, Any] = dict(extra or {})
    meta.update({"format": FORMAT, "version": VERSION, "arrays": names, "state": rest})
    blob = json.dumps(meta, allow_nan=False, separators=(",", ":")).encode("utf-8")
    arrays[_META] = np.frombuffer(blob, dtype=np.uint8)
    buf = io.BytesIO()
    if compress:
        np.savez_compressed(buf, allow_pickle=False, **arrays)
    else:
        np.savez(buf, allow_pickle=False, **arrays)
    return buf.getvalue()


def _member(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    with zf.open(info) as f:
        return np.lib.format.read_array(f, allow_pickle=False)


def _header(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> tuple[tuple[int, ...], np.dtype[Any]]:
    """The shape and dtype an ``.npy`` member declares, checked against the bytes the member holds."""
    with zf.open(info) as f:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise SnapshotError(f"the snapshot member {info.filename!r} has an unsupported .npy version {version}")
        start = f.tell()
    if dtype.hasobject:
        raise SnapshotError(f"the snapshot member {info.filename!r} is an object (pickled) array; refused")
    body = math.prod(shape) * dtype.itemsize
    if start + body != info.file_size:
        raise SnapshotError(
            f"the snapshot member {info.filename!r} declares shape {tuple(shape)} of {dtype} ({body} bytes) but "
            f"holds {info.file_size - start} bytes"
        )
    return tuple(int(n) for n in shape), dtype


#: Called by :func:`decode` with the JSON state and every array's declared (shape, dtype) before any array is
#: inflated; it raises (SnapshotError, or an exception that is not a ValueError) to refuse the archive.
Inspect = Callable[[dict[str, Any], dict[str, tuple[tuple[int, ...], np.dtype[Any]]]], None]


def decode(data: bytes, *, max_bytes: int = MAX_STATE_BYTES, inspect: Inspect | None = None) -> Snapshot:
    """Read bytes written by :func:`encode`, allocating nothing before the archive has been checked.

    In order: the zip directory (at most :data:`MAX_MEMBERS` ``.npy`` members whose declared sizes add up to at
    most ``max_bytes``; reading never goes past a declared size), the JSON member (format, version, an index
    naming exactly the members present), every array's ``.npy`` header (no object dtype; the shape times the
    item size must be the bytes the member holds), then ``inspect`` (the caller's limits), and only then the
    arrays themselves.

    Raises
    ------
    SnapshotError
        Not a zip/npz archive, too large once inflated, a pickled member, a missing or malformed JSON member,
        an unknown format or version, a member whose header disagrees with its size.
    """
    if not data:
        raise SnapshotError("the snapshot is empty")
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            return _decode(zf, max_bytes, inspect)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError, KeyError) as exc:
        if isinstance(exc, SnapshotError):
            raise
        # allow_pickle=False turns a pickled member into ValueError: refuse it with the rest.
        raise SnapshotError(f"the snapshot is not an .npz archive or has an unreadable member ({exc})") from None


def _decode(zf: zipfile.ZipFile, max_bytes: int, inspect: Inspect | None) -> Snapshot:
    infos = zf.infolist()
    if len(infos) > MAX_MEMBERS:
        raise SnapshotError(f"the snapshot has {len(infos)} members, more than the limit of {MAX_MEMBERS}")
    by_name: dict[str, zipfile.ZipInfo] = {}
    for info in infos:
        if not info.filename.endswith(".npy") or info.filename in by_name:
            raise SnapshotError(f"the snapshot has an unexpected member {info.filename[:80]!r}")
        by_name[info.filename[: -len(".npy")]] = info
    total = sum(info.file_size for info in infos)
    if total > max_bytes:
        raise SnapshotError(f"the snapshot inflates to {total} bytes, more than the limit of {max_bytes}")
    meta_info = by_name.pop(_META, None)
    if meta_info is None:
        raise SnapshotError(f"the snapshot has no {_META} JSON member")
    if meta_info.file_size > MAX_META_BYTES:
        raise SnapshotError(
            f"the snapshot's {_META} JSON member inflates to {meta_info.file_size} bytes, more than the limit of "
            f"{MAX_META_BYTES}"
        )
    try:
        raw = _member(zf, meta_info)
    except ValueError as exc:
        raise SnapshotError(f"the snapshot has an unreadable member {_META!r} ({exc})") from None
    if raw.dtype != np.uint8 or raw.ndim != 1:
        raise SnapshotError(f"the snapshot has no {_META} JSON member")
    try:
        meta = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise SnapshotError(f"the snapshot's {_META} member is not JSON ({exc})") from None
    del raw
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise SnapshotError(f"the snapshot is not in the {FORMAT!r} format")
    if meta.get("version") != VERSION:
        raise SnapshotError(f"snapshot version {meta.get('version')!r} is not supported (expected {VERSION})")
    names = meta.pop("arrays", None)
    rest = meta.pop("state", None)
    if not isinstance(names, dict) or not isinstance(rest, dict):
        raise SnapshotError("the snapshot's JSON member lacks 'arrays' or 'state'")
    if set(names) != set(by_name):
        raise SnapshotError("the snapshot's array members do not match its index")
    declared: dict[str, tuple[tuple[int, ...], np.dtype[Any]]] = {}
    for name, key in names.items():
        if not isinstance(key, str) or key in rest or key in declared:
            raise SnapshotError(f"the snapshot's array index has a bad key {key!r}")
        declared[key] = _header(zf, by_name[name])
    if inspect is not None:
        inspect(rest, declared)
    state: dict[str, Any] = dict(rest)
    for name, key in names.items():
        try:
            state[key] = _member(zf, by_name[name])
        except ValueError as exc:
            raise SnapshotError(f"the snapshot has an unreadable member {name!r} ({exc})") from None
    meta.pop("format")
    meta.pop("version")
    return Snapshot(state=state, extra=meta)
