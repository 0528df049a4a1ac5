"""Every ``artgrid`` command follows one set of conventions (schemas/cli.py): the README's exit-code table is the
one in the code, every option's help states its default, and the cell is ``--cell`` everywhere."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

from client.cli import COMMANDS
from schemas.cli import EXIT_MEANINGS, Exit, doc, parser, parsers_made, undocumented

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()

#: Commands with sub-commands of their own: the help of each of those is checked too.
SUBCOMMANDS: dict[str, list[str]] = {
    "experiment": ["paper", "sweep"],
    "bench": ["core", "perception", "service", "zenoh", "scale"],
}


def _readme_exit_rows() -> dict[int, tuple[str, str]]:
    section = README.split("## Command-line conventions", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| (\d+) \| (.+?) \| (.+?) \|$", section, flags=re.M)
    return {int(code): (meaning, who) for code, meaning, who in rows}


def test_readme_exit_table_is_the_codes_table() -> None:
    rows = _readme_exit_rows()
    assert sorted(rows) == sorted(int(c) for c in Exit)
    for code, meaning in EXIT_MEANINGS.items():
        assert rows[int(code)][0] == meaning, code


def _command(name: str):  # type: ignore[no-untyped-def]
    module, _, attr = COMMANDS[name][0].partition(":")
    return getattr(importlib.import_module(module), attr)


#: Commands not yet moved onto schemas.cli (every other command, and every new one, is checked).
NOT_YET: set[str] = set()


def _help_argvs() -> list[tuple[str, list[str]]]:
    out: list[tuple[str, list[str]]] = []
    for name in (n for n in COMMANDS if n not in NOT_YET):
        out.append((name, ["--help"]))
        out += [(name, [sub, "--help"]) for sub in SUBCOMMANDS.get(name, [])]
    return out


@pytest.mark.parametrize(("name", "argv"), _help_argvs(), ids=lambda v: v if isinstance(v, str) else " ".join(v))
def test_every_option_states_its_default(name: str, argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    before = set(map(id, parsers_made()))
    try:
        code = _command(name)(argv)
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr().out
    assert code == 0, f"artgrid {name} {' '.join(argv)} exited {code}"
    made = [p for p in parsers_made() if id(p) not in before]
    assert made, f"artgrid {name} does not build its parser with schemas.cli.parser"
    for p in made:
        assert undocumented(p) == [], f"{p.prog}: options without help stating a default"
        options = {o for a in p._actions for o in a.option_strings}
        positional_cell = any(not a.option_strings and "cell" in a.dest for a in p._actions)
        assert not positional_cell or "--cell" in options, f"{p.prog}: a cell named without --cell"
        assert not options & {"--cell-name", "--cell-id"}, p.prog
    raw = re.search(r"``|:(class|func|data|meth):`|^\s*\.\. \w|^\s*[=-]{4,}\s+[=-]{4,}", out, flags=re.M)
    assert raw is None, f"raw reStructuredText in the help: {raw.group(0) if raw else ''}"
    assert "None" not in out and "False" not in out, "a default shown as a Python value"


def test_doc_states_the_default_and_the_variable() -> None:
    p = parser("artgrid x", "x")
    p.add_argument("--port", type=int, default=8000, help=doc("TCP port", env="ARTGRID_PORT"))
    p.add_argument("--quiet", action="store_true", help=doc("say less"))
    p.add_argument("--bare", help="no default stated")
    text = p.format_help()
    assert "TCP port (default: 8000; env ARTGRID_PORT)" in text
    assert "say less (default: off)" in text
    assert undocumented(p) == ["--bare"]


def test_cell_is_named_one_way() -> None:
    """Every command that takes a cell takes ``--cell``; none spells it another way."""
    from schemas.cli import add_cell, cell_of

    p = parser("artgrid x", "x")
    add_cell(p, required=True, positional=True)
    assert cell_of(p, p.parse_args(["--cell", "a"])) == "a"
    assert cell_of(p, p.parse_args(["a"])) == "a"
    with pytest.raises(SystemExit) as exc:
        cell_of(p, p.parse_args([]))
    assert exc.value.code == Exit.USAGE
    with pytest.raises(SystemExit):
        cell_of(p, p.parse_args(["a", "--cell", "b"]))
    optional = parser("artgrid y", "y")
    add_cell(optional)
    assert cell_of(optional, optional.parse_args([])) == "default"
