"""Network states as bytes: a numpy ``.npz`` archive with a JSON member, and never a pickle.

Layout of the archive (one format for checkpoints and exports):

- ``a0``, ``a1``, ... : the numpy arrays of ``ARTgrid.state_dict()``; their keys are listed in the JSON
  member, so any key (dots, slashes) survives the zip member naming rules;
- ``__meta__`` : a uint8 array holding UTF-8 JSON ``{"format": "artgrid-state", "version": 1,
  "arrays": {"a0": key, ...}, "state": {the JSON-able rest of the state}, ...extra}``.

Exports add ``cell``, ``config``, ``categories`` (metadata only), ``events`` and ``log`` (the observation log,
so the imported cell can itself be replayed) to the JSON member. Reading uses ``allow_pickle=False`` and checks
the declared uncompressed size before inflating anything, so a crafted archive cannot run code or exhaust
memory.
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["FORMAT", "MAX_STATE_BYTES", "VERSION", "Snapshot", "SnapshotError", "decode", "encode"]

FORMAT = "artgrid-state"
VERSION = 1
#: Largest inflated size of an archive (1000 categories per level at 200 x 200 float32 is about 320 MB).
MAX_STATE_BYTES = 1 << 30
_META = "__meta__"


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


def decode(data: bytes) -> Snapshot:
    """Read bytes written by :func:`encode`.

    Raises
    ------
    SnapshotError
        Not a zip/npz archive, too large once inflated, a pickled member, a missing or malformed JSON member,
        an unknown format or version.
    """
    if not data:
        raise SnapshotError("the snapshot is empty")
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            total = sum(info.file_size for info in zf.infolist())
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise SnapshotError(f"the snapshot is not an .npz archive ({exc})") from None
    if total > MAX_STATE_BYTES:
        raise SnapshotError(f"the snapshot inflates to {total} bytes, more than the limit of {MAX_STATE_BYTES}")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            members = {name: npz[name] for name in npz.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        # allow_pickle=False turns a pickled member into ValueError: refuse it with the rest.
        raise SnapshotError(f"the snapshot has an unreadable member ({exc})") from None
    raw = members.pop(_META, None)
    if raw is None or raw.dtype != np.uint8 or raw.ndim != 1:
        raise SnapshotError(f"the snapshot has no {_META} JSON member")
    try:
        meta = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SnapshotError(f"the snapshot's {_META} member is not JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise SnapshotError(f"the snapshot is not in the {FORMAT!r} format")
    if meta.get("version") != VERSION:
        raise SnapshotError(f"snapshot version {meta.get('version')!r} is not supported (expected {VERSION})")
    names = meta.pop("arrays", None)
    rest = meta.pop("state", None)
    if not isinstance(names, dict) or not isinstance(rest, dict):
        raise SnapshotError("the snapshot's JSON member lacks 'arrays' or 'state'")
    if set(names) != set(members):
        raise SnapshotError("the snapshot's array members do not match its index")
    state: dict[str, Any] = dict(rest)
    for name, key in names.items():
        if not isinstance(key, str) or key in state:
            raise SnapshotError(f"the snapshot's array index has a bad key {key!r}")
        state[key] = members[name]
    meta.pop("format")
    meta.pop("version")
    return Snapshot(state=state, extra=meta)
