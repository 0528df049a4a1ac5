"""Cell ownership across instances on one Zenoh network: one writer per cell, announced with liveliness tokens.

Every instance declares, for each of its ``cells`` patterns, a liveliness token::

    artgrid/@owners/<pattern>/<instance>/<zid>

The keys are built and parsed by :mod:`schemas.keys`. ``<pattern>`` and ``<instance>`` are escaped with
:func:`escape_chunk` (``line1-*`` becomes ``line1-%2A``): a pattern's ``*``, ``?`` and ``[`` are Zenoh wildcards
or forbidden characters, so a token is never declared on a wildcard key; ``<zid>`` is the Zenoh session id, which
tells an instance its own tokens apart from those of another instance that happens to carry the same name.

Decided: the ``@owners`` chunk is *verbatim* (it starts with ``@``). Wildcards never match a verbatim chunk, so
``artgrid/**`` (subscribers, ``artgrid/*/categories`` gets, the bridge) never sees ownership keys, and no cell name
can collide with it (cell names start with a letter or a digit). Ownership is read with the literal prefix:
liveliness gets and subscribers on ``artgrid/@owners/**``.

Claiming (:meth:`Ownership.claim`): declare the tokens first, then ask for every live token and refuse when one of
another session has a pattern that overlaps one of ours (:func:`patterns_overlap`). Two instances starting at the
same moment with overlapping patterns may therefore *both* refuse; never both run. A token disappears when its
session closes, or when the router loses the session (a killed process's TCP connection closes at once; a host that
vanishes is noticed after the Zenoh lease, 10 s by default): then another instance may claim the cells.
"""

from __future__ import annotations

import logging
import threading
from typing import Any, Final

import zenoh

from schemas.keys import OWNERS, OWNERS_ALL, OwnerKey, escape_chunk, owner_key, parse_key, unescape_chunk
from service.patterns import patterns_overlap

__all__ = [
    "OWNERS_ROOT",
    "Owner",
    "Ownership",
    "OwnershipConflict",
    "escape_chunk",
    "find_conflict",
    "live_owners",
    "owner_key",
    "parse_owner_key",
    "patterns_overlap",
    "unescape_chunk",
]

log = logging.getLogger(__name__)

OWNERS_ROOT: Final = OWNERS


class OwnershipConflict(RuntimeError):
    """Another live instance owns cells that this instance was asked to own."""


#: One live ownership token: an instance's cell pattern (the parsed key, see :mod:`schemas.keys`).
Owner = OwnerKey


def parse_owner_key(key: str) -> Owner | None:
    """The :class:`Owner` a liveliness key announces, or None if it is not one of ours."""
    parsed = parse_key(key)
    return parsed if isinstance(parsed, OwnerKey) else None


# --- the live table ---------------------------------------------------------------------------------------------


def find_conflict(patterns: list[str], others: list[Owner]) -> str | None:
    """The refusal message if one of ``patterns`` overlaps a pattern another live instance owns, else None."""
    for owner in others:
        for mine in patterns:
            if patterns_overlap(mine, owner.pattern):
                return (
                    f"cells {mine!r} overlap cells {owner.pattern!r} owned by the live instance "
                    f"{owner.instance!r} (Zenoh session {owner.zid}); one writer per cell: stop that instance "
                    "or choose other --cells"
                )
    return None


def live_owners(session: zenoh.Session, timeout: float = 10.0) -> list[Owner]:
    """Every owner token visible from ``session``."""
    found = []
    for reply in session.liveliness().get(OWNERS_ALL, timeout=timeout):
        if reply.ok is not None:
            owner = parse_owner_key(str(reply.ok.key_expr))
            if owner is not None:
                found.append(owner)
    return found


class Ownership:
    """This instance's tokens and the table of every live owner on the network, kept by a liveliness subscriber.

    Parameters
    ----------
    session
        The service's open Zenoh session.
    instance
        This instance's name (``Settings.instance_name``).
    patterns
        Its ``cells`` patterns.
    """

    def __init__(self, session: zenoh.Session, instance: str, patterns: list[str]) -> None:
        self._session = session
        self.instance = instance
        self.patterns = list(patterns)
        self.zid = str(session.info.zid())
        self._lock = threading.Lock()
        self._live: dict[str, Owner] = {}
        self._tokens: list[Any] = []
        self._subscriber: Any = None

    def claim(self, timeout: float = 10.0) -> None:
        """Declare this instance's tokens, then refuse if another session owns an overlapping pattern.

        Raises
        ------
        OwnershipConflict
            Naming the other instance, its pattern and ours; no token of ours is left behind.
        """
        liveliness = self._session.liveliness()
        for pattern in self.patterns:
            self._tokens.append(liveliness.declare_token(owner_key(pattern, self.instance, self.zid)))
        others = [owner for owner in live_owners(self._session, timeout) if owner.zid != self.zid]
        conflict = find_conflict(self.patterns, others)
        if conflict is not None:
            self.release()
            raise OwnershipConflict(conflict)
        with self._lock:
            for owner in others:
                self._live[owner_key(owner.pattern, owner.instance, owner.zid)] = owner
        self._subscriber = liveliness.declare_subscriber(OWNERS_ALL, self._on_token, history=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        owner = parse_owner_key(key)
        if owner is None or owner.zid == self.zid:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                self._live.pop(key, None)
                return
            self._live[key] = owner
        if any(patterns_overlap(mine, owner.pattern) for mine in self.patterns):
            log.error(
                "instance %r (session %s) announces cells %r, which overlap cells this instance owns %r",
                owner.instance, owner.zid, owner.pattern, self.patterns,
            )

    def owners(self) -> list[Owner]:
        """Every live owner of another session, by instance name."""
        with self._lock:
            return sorted(self._live.values(), key=lambda o: (o.instance, o.pattern))

    def owner_of(self, cell: str) -> Owner | None:
        """The live instance of another session whose patterns match ``cell``, or None."""
        for owner in self.owners():
            if owner.owns(cell):
                return owner
        return None

    def release(self) -> None:
        """Undeclare the subscriber and every token (the cells become free for another instance)."""
        for entity in [self._subscriber, *self._tokens]:
            if entity is None:
                continue
            try:
                entity.undeclare()
            except Exception:
                log.debug("undeclare failed", exc_info=True)
        self._subscriber = None
        self._tokens.clear()
