"""Every cross-process contract is spelled once, in ``schemas``: no other module writes an error code or an error
status, a Zenoh key literal, an arm verb or a part type name (docstrings may mention them; code reads the tables).

A new code, key, verb or part type goes into its table in ``schemas``; the modules refer to it by name.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

from schemas.arm import Verb
from schemas.errors import ERRORS
from schemas.keys import ROOT
from schemas.parts import PART_TYPES

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("service", "client", "robot_bridge")
CODES = frozenset(ERRORS)
VERBS = frozenset(v.value for v in Verb)
PART_NAMES = frozenset(p.name for p in PART_TYPES)
KEY_PREFIX = ROOT + "/"
#: The statuses of the table: only ``schemas.errors`` pairs a status with a code. A status is "spelled" when an
#: integer literal of these stands where a status goes (``status=``, ``status_code=``, ``x.status == ...``, a
#: name or key called status); ``http.HTTPStatus`` names are fine.
ERROR_STATUSES = frozenset(s.status for s in ERRORS.values())


def _modules() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py"))


def _docstrings(tree: ast.AST) -> set[int]:
    """ids of the string constants that are docstrings or bare string statements."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            out.add(id(node.value))
    return out


def _is_status(node: ast.AST) -> bool:
    name = node.id if isinstance(node, ast.Name) else node.attr if isinstance(node, ast.Attribute) else None
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        name = node.value
    return name is not None and "status" in name.lower()


def _status_slots(tree: ast.AST) -> set[int]:
    """ids of the integer literals standing where an HTTP status goes."""
    out: set[int] = set()
    for node in ast.walk(tree):
        pairs: list[tuple[ast.AST | None, ast.AST]] = []
        if isinstance(node, ast.keyword):
            pairs.append((ast.Name(node.arg or ""), node.value))
        elif isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            pairs += [(a, b) for a in sides for b in sides if a is not b]
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            pairs += [(t, node.value) for t in targets if node.value is not None]
        elif isinstance(node, ast.Dict):
            pairs += [(k, v) for k, v in zip(node.keys, node.values, strict=True)]
        for slot, value in pairs:
            if slot is not None and _is_status(slot) and isinstance(value, ast.Constant):
                out.add(id(value))
    return out


def _spellings(path: Path, root: Path = REPO) -> Iterator[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    skip = _docstrings(tree)
    statuses = _status_slots(tree)
    for node in ast.walk(tree):
        if not isinstance(node, ast.Constant) or id(node) in skip:
            continue
        value, where = node.value, f"{path.relative_to(root)}:{node.lineno}"
        if isinstance(value, str):
            if KEY_PREFIX in value:
                yield f"{where}: Zenoh key literal {value!r} (build it with schemas.keys)"
            if value in CODES:
                yield f"{where}: error code {value!r} (use its entry of schemas.errors)"
            if value in VERBS:
                yield f"{where}: arm verb {value!r} (use schemas.arm.Verb and its traits)"
            if value in PART_NAMES:
                yield f"{where}: part type name {value!r} (read schemas.parts)"
        elif isinstance(value, int) and value in ERROR_STATUSES and id(node) in statuses:
            yield f"{where}: HTTP error status {value} (use the code's entry of schemas.errors)"


def test_the_guard_sees_every_module() -> None:
    names = {p.relative_to(REPO).as_posix() for p in _modules()}
    assert {"service/api/forward.py", "client/_zenoh_client.py", "robot_bridge/sim_arm.py"} <= names
    assert not any(n.startswith("schemas/") for n in names)


@pytest.mark.parametrize("path", _modules(), ids=lambda p: p.relative_to(REPO).as_posix())
def test_no_contract_is_spelled_outside_schemas(path: Path) -> None:
    found = list(_spellings(path))
    assert not found, "\n".join(found)


def test_the_guard_catches_each_kind(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text(
        '"""Docstrings may say artgrid/<cell>/observe, cell_not_found, MOVEL and cube."""\n'
        'KEY = f"artgrid/{1}/result"\nCODE = "cell_not_found"\nSTATUS = 404\nOTHER = 404\n'
        'VERB = "MOVEL"\nPART = "cube"\n',
        encoding="utf-8",
    )
    found = list(_spellings(bad, tmp_path))
    assert sorted(f.split(": ", 1)[1].split(" ")[0] for f in found) == ["HTTP", "Zenoh", "arm", "error", "part"]
