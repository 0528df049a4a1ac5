"""Network states as bytes: a numpy ``.npz`` archive with a JSON member, and never a pickle.

Layout of the archive (one format for checkpoints and exports):

- ``a0``, ``a1``, ... : the numpy arrays of ``ARTgrid.state_dict()``; their keys are listed in the JSON
  member, so any key (dots, slashes) survives the zip member naming rules;
- ``__meta__`` : a uint8 array holding UTF-8 JSON ``{"format": "artgrid-state", "version": 1,
  "arrays": {"a0": key, ...}, "state": {the JSON-able rest of the state}, ...extra}``.

Members are stored or deflated (:func:`encode`: exports at zlib's default level, so that ``numpy.load`` reads
them), or, in checkpoints (:data:`CHECKPOINT_COMPRESSION`), stored members ``aN.npy.lz4`` each holding its
``.npy`` bytes as one LZ4 frame that declares its size: about as small as zlib's fastest level for these
mostly-zero weights and several times faster to write and read. The content of each frame is checksummed with
XXH3-64, kept in the JSON member (``"checksums": {"aN": "xxh3-64:<16 hex digits>"}``) and checked once the frame
is inflated, so a fault anywhere between the weights and the disk and back is caught as the LZ4 frame's own content
checksum (XXH32) would catch it, at a quarter of its cost: at 1000 Ga2 categories XXH32 was about 60 % of encoding
a checkpoint (see the README's durability section). Frames written with their own content checksum, before, read
as they did (LZ4 checks it); a frame with neither checksum is refused. Checkpoints written before LZ4 (stored or
deflated ``.npy`` members) read the same way.

Exports add ``cell``, ``config``, ``categories`` (metadata only), ``events`` and ``log`` (the observation log,
so the imported cell can itself be replayed) to the JSON member. Reading uses ``allow_pickle=False``, checks the
declared uncompressed sizes (a member never inflates past its declared size: a zip bomb ends at it and fails its
CRC) and every member's ``.npy`` header against the bytes it holds, and lets the caller
check the declared shapes against its limits, all before inflating any array, so a crafted archive can neither
run code nor exhaust memory.

Importing a cell's snapshot is checked here too (:func:`read_cell_snapshot`): the archive, the configuration and
declared shapes against the instance's :class:`ImportLimits`, the network state, every log row
(:func:`log_row`, the bounds of an observation; a stored row is checked the same way when a cell is loaded), the
log's length, and finally that the log learns exactly the memory in the snapshot.
"""

from __future__ import annotations

import io
import json
import math
import re
import zipfile
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from typing import IO, TYPE_CHECKING, Any

import lz4.frame
import numpy as np
import xxhash

from schemas import MAX_ANGLE, MAX_COORD, MAX_OBJECTS, MAX_SCALE, MIN_SCALE
from service.store.base import LogRow

if TYPE_CHECKING:
    from service.artgrid import ARTgrid

__all__ = [
    "CHECKPOINT_COMPRESSION", "FORMAT", "MAX_MEMBERS", "MAX_META_BYTES", "MAX_STATE_BYTES", "VERSION", "ImportLimits",
    "ImportRefused", "ImportTooLarge", "Inspect", "Snapshot", "SnapshotError", "decode", "encode", "log_row",
    "read_cell_snapshot",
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
#: How checkpoints are compressed (:func:`encode`); archives written stored or deflated (before it) read as well.
CHECKPOINT_COMPRESSION = "lz4"
_LZ4 = ".npy.lz4"  # the name ending of an LZ4-framed member
#: The checksum an LZ4 member's content carries in the JSON member: this prefix, then XXH3-64 in hex.
_XXH3 = "xxh3-64:"
#: Bytes inflated to read an LZ4 member's ``.npy`` header (numpy reads headers of at most 10000 bytes).
_HEAD_BYTES = 16384
#: Bytes an LZ4 member is inflated by at a time when it is read (see :func:`_lz4_member`; 1 MiB was the fastest
#: of 256 KiB to 16 MiB).
_CHUNK = 1 << 20
#: How members may be compressed: stored or deflated, what :func:`encode` writes.
_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflated"}


class SnapshotError(ValueError):
    """The bytes are not a usable ARTgrid state archive; the message names the problem."""


@dataclass
class Snapshot:
    """A decoded archive: the network state and the extra JSON members."""

    state: dict[str, Any]
    extra: dict[str, Any] = field(default_factory=dict)


def encode(
    state: Mapping[str, Any], extra: Mapping[str, Any] | None = None, *, compress: bool | int | str = False
) -> bytes:
    """Write ``state`` (arrays + JSON-able values) and ``extra`` JSON into ``.npz`` bytes.

    ``compress``: False stores the members as they are, True deflates them at zlib's default level (6, what
    ``np.savez_compressed`` does; exports), an int 1-9 at that level, ``"lz4"`` stores each array as an LZ4 frame
    (:data:`CHECKPOINT_COMPRESSION`, checkpoints: most weights are zero, so at 200 categories per level the frames
    are about 25x smaller than the raw state, 11 % larger than zlib's level 1 gives, and encoded about 4x faster;
    see the README's durability section). An archive with LZ4 members is read by :func:`decode`, not by
    ``numpy.load``.
    """
    if compress == "lz4":
        return _encode_lz4(state, extra)
    if isinstance(compress, str):
        raise ValueError(f"compression {compress!r} is not one of False, True, 1..9, 'lz4'")
    level = 6 if compress is True else int(compress)
    if not 0 <= level <= 9:
        raise ValueError(f"compression level {level} is not in 0..9")
    arrays = _arrays(state, extra)
    buf = io.BytesIO()
    if not level:
        np.savez(buf, allow_pickle=False, **arrays)
        return buf.getvalue()
    # np.savez_compressed has no level: the same archive (zip64 members of .npy bytes), written here.
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=level) as zf:
        for name, value in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.ascontiguousarray(value), allow_pickle=False)
    return buf.getvalue()


def _arrays(state: Mapping[str, Any], extra: Mapping[str, Any] | None) -> dict[str, np.ndarray]:
    """The archive's members by name: ``a0``, ``a1``, ... for the state's arrays, then the JSON member."""
    arrays, names, rest = _split(state)
    arrays[_META] = _meta(names, rest, extra)
    return arrays


def _split(state: Mapping[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, str], dict[str, Any]]:
    """The state's arrays by member name (``a0``, ``a1``, ...), the state key of each member, and the rest."""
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
    return arrays, names, rest


def _meta(names: dict[str, str], rest: dict[str, Any], extra: Mapping[str, Any] | None,
          checksums: dict[str, str] | None = None) -> np.ndarray:
    """The JSON member: ``extra``, then the format, version, index and the rest of the state (and the checksums)."""
    meta: dict[str, Any] = dict(extra or {})
    meta.update({"format": FORMAT, "version": VERSION, "arrays": names, "state": rest})
    if checksums is not None:
        meta["checksums"] = checksums
    blob = json.dumps(meta, allow_nan=False, separators=(",", ":")).encode("utf-8")
    return np.frombuffer(blob, dtype=np.uint8)


def _npy_head(array: np.ndarray) -> bytes:
    head = io.BytesIO()
    np.lib.format.write_array_header_2_0(head, np.lib.format.header_data_from_array_1_0(array))
    return head.getvalue()


def _encode_lz4(state: Mapping[str, Any], extra: Mapping[str, Any] | None) -> bytes:
    # A stored zip: every array as ``aN.npy.lz4``, one LZ4 frame of its ``.npy`` bytes (header, then the array's own
    # buffer: no copy of the array is made) with their size, then the JSON member as plain ``.npy`` with the XXH3-64
    # of each frame's content. The compressor and the hash release the interpreter lock, so a background
    # checkpoint barely holds it.
    arrays, names, rest = _split(state)
    frames: dict[str, bytes] = {}
    checksums: dict[str, str] = {}
    for name, value in arrays.items():
        array = np.ascontiguousarray(value)
        head = _npy_head(array)
        body = array.reshape(-1).view(np.uint8).data  # the array's own bytes, not a copy
        packer = lz4.frame.LZ4FrameCompressor(compression_level=0, content_checksum=False)
        frames[name] = (packer.begin(len(head) + body.nbytes) + packer.compress(head) + packer.compress(body)
                        + packer.flush())
        digest = xxhash.xxh3_64(head)
        digest.update(body)
        checksums[name] = _XXH3 + digest.hexdigest()
    meta = _meta(names, rest, extra, checksums)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for name, frame in frames.items():
            with zf.open(f"{name}{_LZ4}", "w", force_zip64=True) as out:
                out.write(frame)
        zf.writestr(f"{_META}.npy", _npy_head(meta) + meta.tobytes())
    return buf.getvalue()


def _lz4_size(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> tuple[int, bool]:
    """The size an LZ4 member's frame declares for its content, and whether the frame checksums its content (read
    from the frame's header alone)."""
    with zf.open(info) as f:
        head = f.read(32)
    try:
        frame = lz4.frame.get_frame_info(head)
        size = int(frame["content_size"])
        checked = bool(frame["content_checksum"])
    except (RuntimeError, KeyError, ValueError) as exc:
        raise SnapshotError(f"the snapshot member {info.filename!r} is not an LZ4 frame ({exc})") from None
    if size <= 0:
        raise SnapshotError(f"the snapshot member {info.filename!r} is an LZ4 frame that does not declare its size")
    return size, checked


def _lz4_bytes(zf: zipfile.ZipFile, info: zipfile.ZipInfo, limit: int) -> bytes:
    """At most ``limit`` bytes of an LZ4 member's content, never inflating more than that."""
    d = lz4.frame.LZ4FrameDecompressor()
    try:
        return bytes(d.decompress(zf.read(info), max_length=limit))
    except RuntimeError as exc:
        raise SnapshotError(f"the snapshot has an unreadable member {info.filename!r} ({exc})") from None


def _lz4_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, size: int, checksum: str | None) -> np.ndarray:
    """An LZ4 member's array: its frame inflated to exactly the ``size`` it declares and checked to end there (the
    frame's own content checksum, if it has one, verified at that end), then its content against ``checksum`` (the
    JSON member's, if any).

    The frame is inflated :data:`_CHUNK` bytes at a time straight into the array's memory. Inflated whole, it
    went into a fresh buffer as large as the array, then was copied into the array: a 160 MB member (1000 Ga2
    categories) took 450-800 ms, now about 190 ms, most of the difference the first touch of the fresh buffer's
    pages.
    """
    d = lz4.frame.LZ4FrameDecompressor()
    digest = xxhash.xxh3_64()
    head = b""  # the content's first bytes until its .npy header can be read
    layout: tuple[tuple[int, ...], bool, np.dtype[Any]] | None = None
    body = np.empty(0, np.uint8)
    done = filled = 0
    try:
        piece = d.decompress(zf.read(info), max_length=min(_CHUNK, size + 1))
        while piece:
            done += len(piece)
            if done > size:
                raise SnapshotError(f"the snapshot member {info.filename!r} inflates past the {size} bytes it declares")
            digest.update(piece)
            if layout is None:
                head += piece
                if len(head) >= min(size, _HEAD_BYTES):
                    f = io.BytesIO(head)
                    layout = _npy_layout(f, info)
                    body = np.empty(size - f.tell(), np.uint8)
                    filled = len(head) - f.tell()
                    body[:filled] = np.frombuffer(head, np.uint8, offset=f.tell())
                    head = b""
            else:
                body[filled : filled + len(piece)] = np.frombuffer(piece, np.uint8)
                filled += len(piece)
            if d.eof:
                break
            piece = d.decompress(b"", max_length=min(_CHUNK, size + 1 - done))
    except RuntimeError as exc:
        raise SnapshotError(f"the snapshot has an unreadable member {info.filename!r} ({exc})") from None
    if done != size or not d.eof or layout is None:
        raise SnapshotError(f"the snapshot member {info.filename!r} does not inflate to the {size} bytes it declares")
    if checksum is not None and _XXH3 + digest.hexdigest() != checksum:
        raise SnapshotError(f"the snapshot member {info.filename!r} does not match its checksum: its content changed "
                            "after it was written")
    shape, fortran, dtype = layout
    return body.view(dtype).reshape(shape, order="F" if fortran else "C")


def _member(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    with zf.open(info) as f:
        return np.lib.format.read_array(f, allow_pickle=False)


def _npy_layout(f: IO[bytes], info: zipfile.ZipInfo) -> tuple[tuple[int, ...], bool, np.dtype[Any]]:
    """The (shape, Fortran order, dtype) of the ``.npy`` header ``f`` starts with, ``f`` left at the array's data."""
    version = np.lib.format.read_magic(f)
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(f)
    if version == (2, 0):
        return np.lib.format.read_array_header_2_0(f)
    raise SnapshotError(f"the snapshot member {info.filename!r} has an unsupported .npy version {version}")


def _header(zf: zipfile.ZipFile, info: zipfile.ZipInfo, lz4_size: int | None = None
            ) -> tuple[tuple[int, ...], np.dtype[Any]]:
    """The shape and dtype an ``.npy`` member declares, checked against the bytes the member holds (an LZ4
    member's: the ``lz4_size`` its frame declares, the header read from the frame's first bytes)."""
    with io.BytesIO(_lz4_bytes(zf, info, _HEAD_BYTES)) if lz4_size is not None else zf.open(info) as f:
        shape, _, dtype = _npy_layout(f, info)
        start = f.tell()
    if dtype.hasobject:
        raise SnapshotError(f"the snapshot member {info.filename!r} is an object (pickled) array; refused")
    body = math.prod(shape) * dtype.itemsize
    holds = info.file_size if lz4_size is None else lz4_size
    if start + body != holds:
        raise SnapshotError(
            f"the snapshot member {info.filename!r} declares shape {tuple(shape)} of {dtype} ({body} bytes) but "
            f"holds {holds - start} bytes"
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
    framed: dict[str, int] = {}  # LZ4 members: name -> the size their frame declares
    self_checked: set[str] = set()  # LZ4 members whose frame checksums its own content
    for info in infos:
        ending = _LZ4 if info.filename.endswith(_LZ4) else ".npy"
        name = info.filename[: -len(ending)]
        if not info.filename.endswith(ending) or name in by_name or (ending == _LZ4 and name == _META):
            raise SnapshotError(f"the snapshot has an unexpected member {info.filename[:80]!r}")
        if info.compress_type not in _METHODS or (ending == _LZ4 and info.compress_type != zipfile.ZIP_STORED):
            raise SnapshotError(
                f"the snapshot member {info.filename[:80]!r} uses compression method {info.compress_type}; only "
                "stored and deflated members (LZ4 frames stored) are read"
            )
        by_name[name] = info
        if ending == _LZ4:
            framed[name], checked = _lz4_size(zf, info)
            if checked:
                self_checked.add(name)
    total = sum(framed.get(name, info.file_size) for name, info in by_name.items())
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
    checksums = meta.pop("checksums", {})
    if not isinstance(checksums, dict) or not all(
        name in framed and isinstance(value, str) and re.fullmatch(_XXH3 + "[0-9a-f]{16}", value)
        for name, value in checksums.items()
    ):
        raise SnapshotError("the snapshot's checksums are not an XXH3-64 checksum for each of some LZ4 members")
    for name in framed:
        if name not in checksums and name not in self_checked:
            raise SnapshotError(f"the snapshot member {by_name[name].filename!r} carries no checksum of its content")
    declared: dict[str, tuple[tuple[int, ...], np.dtype[Any]]] = {}
    for name, key in names.items():
        if not isinstance(key, str) or key in rest or key in declared:
            raise SnapshotError(f"the snapshot's array index has a bad key {key!r}")
        declared[key] = _header(zf, by_name[name], framed.get(name))
    if inspect is not None:
        inspect(rest, declared)
    state: dict[str, Any] = dict(rest)
    for name, key in names.items():
        try:
            size = framed.get(name)
            state[key] = (_member(zf, by_name[name]) if size is None
                          else _lz4_member(zf, by_name[name], size, checksums.get(name)))
        except SnapshotError:
            raise
        except ValueError as exc:
            raise SnapshotError(f"the snapshot has an unreadable member {name!r} ({exc})") from None
    meta.pop("format")
    meta.pop("version")
    return Snapshot(state=state, extra=meta)


# -- importing a cell's snapshot ---------------------------------------------------------------------------------


class ImportRefused(SnapshotError):
    """A cell snapshot that must not be imported; the message names the problem (the service answers 422)."""


class ImportTooLarge(ImportRefused):
    """A cell snapshot over a size limit of the instance (the service answers 413)."""


@dataclass(frozen=True)
class ImportLimits:
    """What one imported snapshot may cost: its inflated bytes, its log's length, its grid's largest side."""

    max_bytes: int
    max_events: int
    max_grid_side: int


#: Applies one log row to a network exactly as the live service learns it (``service.core.replay.apply_row``).
ApplyRow = Callable[["ARTgrid", LogRow], object]


def read_cell_snapshot(
    data: bytes, limits: ImportLimits, types: Collection[int], apply_row: ApplyRow
) -> tuple[ARTgrid, list[LogRow]]:
    """The network and log of an exported cell, checked completely before anything is changed.

    In order, and before anything large is allocated: the archive (:func:`decode`, at most ``limits.max_bytes``
    inflated), the configuration (one the network accepts, sides at most ``limits.max_grid_side``) and the
    declared weight shapes; then the network state (its object types among ``types``), every log row
    (:func:`log_row`), the log's length (at most ``limits.max_events``, and the number of events the network
    learned), and last that a fresh network learns exactly this memory from the log (``apply_row`` row by row).

    Raises
    ------
    ImportTooLarge
        The log is longer than ``limits.max_events``.
    ImportRefused
        Anything else; the message names the problem.
    """
    # The network is imported here, not with the module: the store's other users (migrate, leases) do without it.
    from service.artgrid import ARTgrid, ARTgridConfig

    def inspect(rest: dict[str, Any], declared: dict[str, tuple[tuple[int, ...], np.dtype[Any]]]) -> None:
        try:
            config = ARTgridConfig.from_dict(rest.get("config"))  # type: ignore[arg-type]
        except (ValueError, TypeError, AttributeError, KeyError) as exc:
            raise ImportRefused(f"the snapshot's configuration is refused: {exc}") from None
        if max(config.shape) > limits.max_grid_side:
            raise ImportRefused(
                f"the snapshot's configuration: grid shape {config.shape[0]} x {config.shape[1]} exceeds the "
                f"largest side of {limits.max_grid_side} (--max-grid-side)"
            )
        for level in ("ga1", "ga2"):
            shape: tuple[int, ...] = declared[f"{level}.weights"][0] if f"{level}.weights" in declared else ()
            if len(shape) != 3 or shape[1:] != config.shape:
                raise ImportRefused(
                    f"the snapshot's {level}.weights have shape {shape}, not (K, {config.shape[0]}, "
                    f"{config.shape[1]}) as its configuration says"
                )

    try:
        snap = decode(data, max_bytes=limits.max_bytes, inspect=inspect)
    except ImportRefused:
        raise
    except SnapshotError as exc:
        raise ImportRefused(f"not a cell snapshot: {exc}") from None
    known = np.array(sorted(types), np.int64)
    for level in ("ga1", "ga2"):
        found = snap.state.get(f"{level}.mto_types")
        if isinstance(found, np.ndarray) and found.size and not np.isin(found, known).all():
            bad = int(found[~np.isin(found, known)][0])
            raise ImportRefused(f"the snapshot's {level} object matrix has an unknown object type {bad!r}")
    try:
        net = ARTgrid.from_state(snap.state)
    except (ValueError, TypeError) as exc:
        raise ImportRefused(f"the snapshot's network state is inconsistent: {exc}") from None
    raw_log = snap.extra.get("log", [])
    if not isinstance(raw_log, list):
        raise ImportRefused("the snapshot's 'log' member must be a list")
    if len(raw_log) > limits.max_events:
        raise ImportTooLarge(
            f"the snapshot's log has {len(raw_log)} events, more than the limit of {limits.max_events} "
            "(--max-import-events)"
        )
    rows = [log_row(i, r, types) for i, r in enumerate(raw_log)]
    del snap, raw_log
    if len(rows) != net.n_events:
        raise ImportRefused(f"the snapshot's log has {len(rows)} events but its network learned {net.n_events}")
    # The memory must be what its log learns (the store's promise: memory = replay of the log).
    fresh = ARTgrid(net.config)
    for i, row in enumerate(rows):
        try:
            apply_row(fresh, row)
        except ValueError as exc:
            raise ImportRefused(f"snapshot log[{i}] cannot be learned: {exc}") from None
    differs = _first_difference(fresh.state_dict(), net.state_dict())
    if differs is not None:
        raise ImportRefused(f"the snapshot's memory is not what its log learns (they differ in {differs})")
    return net, rows


def _first_difference(a: dict[str, Any], b: dict[str, Any]) -> str | None:
    """The first key whose values differ between two state dicts, or None."""
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key), b.get(key)
        if isinstance(x, np.ndarray) and isinstance(y, np.ndarray):
            if x.shape != y.shape or not np.allclose(x, y, rtol=0.0, atol=1e-6):
                return key
        elif x != y:
            return key
    return None


def _finite(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        raise ImportRefused(f"{where} must be a finite number, got {v!r}")
    return float(v)


def _bounded(v: Any, where: str, lo: float, hi: float) -> float:
    out = _finite(v, where)
    if not lo <= out <= hi:
        raise ImportRefused(f"{where} must lie in [{lo:g}, {hi:g}], got {v!r}")
    return out


def log_row(i: int, r: Any, types: Collection[int], where: str | None = None) -> LogRow:
    """Log row ``i`` of a snapshot (JSON) as a :class:`LogRow` (id ``i + 1``), within the bounds of an observation.

    ``types`` are the object type ids of the catalog; ``where`` names the row in errors (default
    ``snapshot log[i]``).

    Raises
    ------
    ImportRefused
        Not an object, 1..MAX_OBJECTS objects each ``[type, x, y, rotation, scale]`` of a known type with finite
        values in bounds, a sequence of distinct indices into them, a finite ``ts``; the message names the field.
    """
    where = f"snapshot log[{i}]" if where is None else where
    if not isinstance(r, dict):
        raise ImportRefused(f"{where} must be an object")
    objects = r.get("objects")
    if not isinstance(objects, list) or not objects or len(objects) > MAX_OBJECTS:
        raise ImportRefused(f"{where}.objects must be a list of 1..{MAX_OBJECTS} objects")
    objs = []
    for j, o in enumerate(objects):
        if not isinstance(o, list) or len(o) != 5:
            raise ImportRefused(f"{where}.objects[{j}] must be [type, x, y, rotation, scale]")
        t = o[0]
        if isinstance(t, bool) or not isinstance(t, int) or t not in types:
            raise ImportRefused(f"{where}.objects[{j}]: unknown object type {t!r}")
        at = f"{where}.objects[{j}]"
        x, y = (_bounded(v, at, -MAX_COORD, MAX_COORD) for v in o[1:3])
        rot = _bounded(o[3], f"{at} rotation", -MAX_ANGLE, MAX_ANGLE)
        scale = _bounded(o[4], f"{at} scale", MIN_SCALE, MAX_SCALE)
        objs.append((int(t), x, y, rot, scale))
    seq = r.get("sequence")
    sequence: tuple[int, ...] | None = None
    if seq is not None:
        if (
            not isinstance(seq, list)
            or any(isinstance(k, bool) or not isinstance(k, int) or not 0 <= k < len(objs) for k in seq)
            or len(set(seq)) != len(seq)
        ):
            raise ImportRefused(f"{where}.sequence must list distinct indices into its objects")
        sequence = tuple(seq)
    ts = r.get("ts", 0.0)
    source = r.get("source", "import")
    return LogRow(
        id=i + 1,
        cell="",
        ts=_finite(ts, f"{where}.ts"),
        source=str(source)[:64] if isinstance(source, str) else "import",
        mode="learn",
        objects=tuple(objs),
        sequence=sequence,
    )
