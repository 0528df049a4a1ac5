"""The Zenoh keys of ARTgrid: a builder for every key and the one parser that reads them back.

Every key lives under ``artgrid``; ``<cell>`` is one key chunk, a valid cell name (or, where a subscriber or a
get wants many cells, a chunk with wildcards such as ``*`` or ``line-$*``)::

    artgrid/<cell>/observe        put   an observation (service: learned or recognized in arrival order)
    artgrid/<cell>/result         sub   every reply of the service's hub, ObserveReply JSON
    artgrid/<cell>/error          sub   ErrorReply JSON for a put on ``observe`` that could not be used
    artgrid/<cell>/learn          get   learn the query's payload, reply ObserveReply JSON
    artgrid/<cell>/recognize      get   recognize the query's payload, reply ObserveReply JSON
    artgrid/<cell>/categories     get   CategoryTree JSON; ``?id=N``: the CategoryInfo of category N
    artgrid/<cell>/info           get   CellInfo JSON of the cell (a wildcard: every instance's cells)
    artgrid/<cell>/call           get   one operation on the cell's hub, asked by another instance
    artgrid/<cell>/background     get   the cell's empty-table image (PNG/JPEG payload) -> CameraInfo JSON
    artgrid/<cell>/plan           get   BuildRequest JSON -> the BuildOrder the service would send
    artgrid/<cell>/build/request  put   BuildRequest JSON: the service plans it and publishes the order
    artgrid/<cell>/build          put   a BuildOrder for the cell's robot bridge
    artgrid/<cell>/arm/events     sub   the bridge's BuildEvent JSON
    artgrid/<cell>/arm/abort      put   abort the build under way
    artgrid/@owners/<pattern>/<instance>/<zid>   liveliness token of an instance's cell pattern
    artgrid/@bridges/<cell>/<id>                 liveliness token of a robot bridge serving the cell (or ``*``)

Who serves which key, and the payloads, are described where they are served (``service.bus.zenoh_bus``,
``service.bus.builds``, ``robot_bridge.zenoh_link``). Nothing outside ``schemas`` writes a key literal; a test
holds every module to it.

>>> cell_key("cell-1", Topic.RESULT)
'artgrid/cell-1/result'
>>> parse_key("artgrid/cell-1/arm/events")
CellKey(cell='cell-1', topic=<Topic.ARM_EVENTS: 'arm/events'>)
>>> parse_key("artgrid/*/result") is None      # a wildcard names no cell
True
>>> parse_key(owner_key("line-*", "inst-a", "ab12"))
OwnerKey(pattern='line-*', instance='inst-a', zid='ab12')
"""

from __future__ import annotations

import fnmatch
import re
from dataclasses import dataclass
from enum import StrEnum
from typing import Final

from schemas._types import CELL_PATTERN

__all__ = [
    "BRIDGES",
    "EVERYTHING",
    "KEY_FORM",
    "OWNERS",
    "OWNERS_ALL",
    "ROOT",
    "CellKey",
    "OwnerKey",
    "Topic",
    "bridge_token",
    "bridges_of",
    "cell_key",
    "escape_chunk",
    "owner_key",
    "parse_key",
    "selector",
    "unescape_chunk",
]

ROOT: Final = "artgrid"
#: Every key of every cell (not the ownership tokens: ``@owners`` is a verbatim chunk no wildcard matches).
EVERYTHING: Final = f"{ROOT}/**"
#: The prefix of the ownership liveliness tokens; verbatim (starts with ``@``), so no cell name can collide.
OWNERS: Final = f"{ROOT}/@owners"
#: Every ownership token.
OWNERS_ALL: Final = f"{OWNERS}/**"
#: The prefix of the bridges' liveliness tokens: the service sends a build order only while one covers its cell.
BRIDGES: Final = f"{ROOT}/@bridges"
#: How a cell's key reads, for error messages.
KEY_FORM: Final = f"{ROOT}/<cell>/<topic>"

_CELL_RE: Final = re.compile(CELL_PATTERN)
_PLAIN: Final = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-.")


class Topic(StrEnum):
    """What follows the cell in a cell's key."""

    OBSERVE = "observe"
    RESULT = "result"
    ERROR = "error"
    LEARN = "learn"
    RECOGNIZE = "recognize"
    CATEGORIES = "categories"
    INFO = "info"
    CALL = "call"
    BACKGROUND = "background"
    PLAN = "plan"
    BUILD = "build"
    BUILD_REQUEST = "build/request"
    ARM_EVENTS = "arm/events"
    ARM_ABORT = "arm/abort"


@dataclass(frozen=True)
class CellKey:
    """A concrete key of one cell."""

    cell: str
    topic: Topic


@dataclass(frozen=True)
class OwnerKey:
    """One ownership token: an instance (``zid``: its Zenoh session) owns the cells matching ``pattern``."""

    pattern: str
    instance: str
    zid: str

    def owns(self, cell: str) -> bool:
        return fnmatch.fnmatchcase(cell, self.pattern)


def cell_key(cell: str, topic: Topic) -> str:
    """The key of ``topic`` for ``cell`` (a cell name, or a chunk with wildcards for subscribers and gets)."""
    return f"{ROOT}/{cell}/{topic.value}"


def bridge_token(cell: str, bridge_id: str) -> str:
    """The liveliness token a bridge serving ``cell`` (a name or ``*``) holds; ``bridge_id`` tells bridges apart.

    >>> bridge_token("cell-1", "b1"), bridge_token("*", "b2")
    ('artgrid/@bridges/cell-1/b1', 'artgrid/@bridges/*/b2')
    """
    return f"{BRIDGES}/{cell}/{escape_chunk(bridge_id)}"


def bridges_of(cell: str) -> str:
    """The key expression that finds the tokens of the bridges serving ``cell`` (a ``*`` token matches too)."""
    return f"{BRIDGES}/{cell}/**"


def selector(key: str, **params: str | int) -> str:
    """``key`` with Zenoh selector parameters, e.g. ``selector(k, id=3)`` -> ``k?id=3``."""
    if not params:
        return key
    return key + "?" + ";".join(f"{k}={v}" for k, v in params.items())


def escape_chunk(text: str) -> str:
    """``text`` as one plain Zenoh key chunk: every character outside ``A-Z a-z 0-9 _ - .`` becomes ``%XX``.

    >>> escape_chunk("line1-*"), escape_chunk("host:8000")
    ('line1-%2A', 'host%3A8000')
    """
    return "".join(c if c in _PLAIN else "".join(f"%{b:02X}" for b in c.encode()) for c in text) or "%"


def unescape_chunk(chunk: str) -> str:
    """The inverse of :func:`escape_chunk`."""
    if chunk == "%":
        return ""
    out = bytearray()
    i = 0
    while i < len(chunk):
        if chunk[i] == "%" and i + 3 <= len(chunk):
            try:
                out.append(int(chunk[i + 1 : i + 3], 16))
                i += 3
                continue
            except ValueError:
                pass
        out.extend(chunk[i].encode())
        i += 1
    return out.decode(errors="replace")


def owner_key(pattern: str, instance: str, zid: str) -> str:
    """The liveliness key of one cell pattern of one instance (each part escaped into one chunk)."""
    return f"{OWNERS}/{escape_chunk(pattern)}/{escape_chunk(instance)}/{escape_chunk(zid)}"


_TOPICS: Final = {t.value: t for t in Topic}


def parse_key(key: str) -> CellKey | OwnerKey | None:
    """What a concrete key names, or None when it is not one of ours.

    None also for a key whose cell chunk is not a valid cell name (wildcards included) or whose topic is unknown.
    """
    root, sep, rest = key.partition("/")
    if root != ROOT or not sep:
        return None
    first, _, tail = rest.partition("/")
    if first == OWNERS.rpartition("/")[2]:
        parts = tail.split("/")
        if len(parts) != 3:
            return None
        pattern, instance, zid = (unescape_chunk(p) for p in parts)
        return OwnerKey(pattern, instance, zid)
    topic = _TOPICS.get(tail)
    if topic is None or not _CELL_RE.fullmatch(first):
        return None
    return CellKey(first, topic)
