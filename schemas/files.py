"""Files more than one process reads or writes: the token file, JSON/YAML configuration files, atomic writes.

The service and the clients read the same token file (``--token-file``, ``$ARTGRID_TOKEN_FILE``): its first
line, stripped. Catalogs and calibrations are JSON (``.json``) or YAML (any other suffix). Snapshots and the
simulated arm's world file are written atomically: a temporary file in the same folder, flushed to disk, then
renamed over the target, so a crash never leaves a truncated file under the name asked for.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import yaml

__all__ = ["load_structured", "read_token_file", "write_atomically"]


def read_token_file(path: str | os.PathLike[str]) -> str:
    """The token in ``path``: its first line, stripped.

    Raises
    ------
    ValueError
        The file cannot be read, or its first line is empty.
    """
    try:
        lines = Path(path).read_text(encoding="utf-8").strip().splitlines()
    except OSError as exc:
        raise ValueError(f"cannot read token file {path}: {exc.strerror}") from None
    if not lines or not lines[0].strip():
        raise ValueError(f"token file {path} is empty")
    return lines[0].strip()


def load_structured(path: str | os.PathLike[str], what: str) -> Any:
    """The parsed content of a JSON (``.json``) or YAML file; ``what`` names it in errors (``"catalog file"``).

    Raises
    ------
    ValueError
        The file cannot be read or does not parse.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"cannot read {what} {str(p)!r}: {exc.strerror or exc}") from None
    try:
        return json.loads(text) if p.suffix.lower() == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise ValueError(f"{what} {str(p)!r} is not valid {p.suffix.lstrip('.').upper() or 'YAML'}: {exc}") from None


def write_atomically(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` so that ``path`` holds either the old content or all of the new."""
    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
