"""The one check of a request path that crosses a boundary (REST, and the Zenoh ``rest`` envelope).

A path is routed, forwarded and compared as text (``/cells/<cell>/...`` decides which cell's owner answers), but
the server that finally runs it normalises it: ``/cells/a/../b/reset`` would be checked as a request about ``a``
and run as one about ``b``. So a path is refused unless it is already canonical, whether its dot-segments are
written out or percent-encoded.

>>> canonical_path("/cells/line-1/categories/3")
'/cells/line-1/categories/3'
>>> canonical_path("/cells/a/%2E%2e/b/reset")
Traceback (most recent call last):
...
ValueError: path '/cells/a/%2E%2e/b/reset' has a dot-segment ('..'); send the path it stands for
"""

from __future__ import annotations

from urllib.parse import unquote

__all__ = ["MAX_PATH", "canonical_path"]

#: Longest path accepted.
MAX_PATH = 2048


def canonical_path(path: str) -> str:
    """``path`` unchanged if it is canonical; ValueError naming the problem otherwise.

    Refused: not starting with ``/``, longer than :data:`MAX_PATH`, a control character, backslash, ``?`` or ``#``
    (the query travels apart), an empty
    segment (``//``), and a ``.`` or ``..`` segment, written out or percent-encoded (also encoded twice, or an
    encoded ``/`` or ``\\`` that would make one).
    """
    if not isinstance(path, str) or not path.startswith("/"):
        raise ValueError(f"path {path!r} must be absolute")
    if len(path) > MAX_PATH:
        raise ValueError(f"path is longer than {MAX_PATH} characters")
    decoded = path
    for _ in range(3):  # %252e%252e is %2e%2e is ..: decode until nothing changes
        again = unquote(decoded)
        if again == decoded:
            break
        decoded = again
    else:
        raise ValueError(f"path {path[:200]!r} is percent-encoded too many times")
    if any(ord(ch) < 0x20 or ch in "\\\x7f?#" for ch in decoded):
        raise ValueError(f"path {path[:200]!r} has a control character, backslash, '?' or '#'")
    for segment in decoded.split("/")[1:]:
        if segment in (".", ".."):
            raise ValueError(f"path {path[:200]!r} has a dot-segment ({segment!r}); send the path it stands for")
    if "//" in decoded:
        raise ValueError(f"path {path[:200]!r} has an empty segment")
    return path
