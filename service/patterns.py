"""Cell name patterns (``fnmatch``, as in ``--cells``): whether two of them can match one name.

Both ownership checks use it: the liveliness tokens on the Zenoh network (:mod:`service.bus.ownership`) and the
leases in a shared database (:mod:`service.store.postgres`).
"""

from __future__ import annotations

from typing import Final

__all__ = ["patterns_overlap"]

#: The characters a cell name can hold (schemas.CELL_PATTERN); patterns are compared over this alphabet.
_CELL_CHARS: Final = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")
_STAR: Final = None


def _tokens(pattern: str) -> list[frozenset[str] | None]:
    """An fnmatch pattern as a list of steps: None for ``*``, else the set of cell characters one step matches."""
    out: list[frozenset[str] | None] = []
    i, n = 0, len(pattern)
    while i < n:
        c = pattern[i]
        i += 1
        if c == "*":
            if not out or out[-1] is not _STAR:
                out.append(_STAR)
        elif c == "?":
            out.append(_CELL_CHARS)
        elif c == "[":
            j = i
            if j < n and pattern[j] == "!":
                j += 1
            if j < n and pattern[j] == "]":
                j += 1
            while j < n and pattern[j] != "]":
                j += 1
            if j >= n:  # no closing bracket: fnmatch reads '[' literally
                out.append(frozenset("[") & _CELL_CHARS)
                continue
            body = pattern[i:j]
            i = j + 1
            negate = body.startswith("!")
            if negate:
                body = body[1:]
            chars: set[str] = set()
            k = 0
            while k < len(body):
                if k + 2 < len(body) and body[k + 1] == "-":
                    lo, hi = body[k], body[k + 2]
                    chars.update(ch for ch in _CELL_CHARS if lo <= ch <= hi)
                    k += 3
                else:
                    chars.add(body[k])
                    k += 1
            out.append(frozenset(_CELL_CHARS - chars) if negate else frozenset(chars) & _CELL_CHARS)
        else:
            out.append(frozenset(c) & _CELL_CHARS)
    return out


def patterns_overlap(a: str, b: str) -> bool:
    """Whether some cell name matches both fnmatch patterns (``line1-*`` and ``line1-a`` do; ``a-*`` and ``b-*``
    do not).

    The two patterns are walked side by side as automata over the characters of cell names; the length limit and
    the first-character rule of cell names are ignored, so a rare overlap only in names that cannot exist is still
    called an overlap (the safe side for one writer per cell).

    Examples
    --------
    >>> patterns_overlap("line1-*", "line1-a"), patterns_overlap("line1-*", "line2-*"), patterns_overlap("*", "x")
    (True, False, True)
    >>> patterns_overlap("cell-?", "cell-10"), patterns_overlap("cell-[0-4]*", "cell-7*")
    (False, False)
    """
    ta, tb = _tokens(a), _tokens(b)
    seen: set[tuple[int, int]] = set()
    todo = [(0, 0)]
    while todo:
        state = todo.pop()
        if state in seen:
            continue
        seen.add(state)
        i, j = state
        if i == len(ta) and j == len(tb):
            return True
        sa = ta[i] if i < len(ta) else False
        sb = tb[j] if j < len(tb) else False
        if sa is _STAR:
            todo.append((i + 1, j))  # the star matches nothing more
        if sb is _STAR:
            todo.append((i, j + 1))
        if sa is False or sb is False:
            continue
        # Both consume one character: a star stays where it is, a set moves on.
        if sa is _STAR and sb is _STAR:
            continue  # consuming under two stars changes nothing
        if sa is _STAR:
            assert isinstance(sb, frozenset)
            if sb:
                todo.append((i, j + 1))
        elif sb is _STAR:
            if sa:
                todo.append((i + 1, j))
        elif isinstance(sa, frozenset) and isinstance(sb, frozenset) and sa & sb:
            todo.append((i + 1, j + 1))
    return False
