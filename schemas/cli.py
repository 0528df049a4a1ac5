"""The contract every ``artgrid`` command keeps with its caller: exit codes, one-line errors, documented options.

Exit codes are the same for every command (the README's table is checked against :data:`EXIT_MEANINGS`):

====  ==============  =================================================================================================
0     ``OK``          success
1     ``FAILED``      the service refused the request, an input is unusable, or the work failed (a build aborted)
2     ``USAGE``       wrong usage: unknown option, missing or malformed argument, or a bad setting (flag or variable)
3     ``UNREACHABLE`` the service, the Zenoh router or the arm could not be reached, or gave no reply in time
4     ``CANNOT_START`` cannot run here: a port in use, the data folder unusable or held by another process, the
                      cells owned by another live instance
130   ``INTERRUPTED`` stopped by Ctrl-C before it finished
====  ==============  =================================================================================================

A command reports a failure as one line on stderr, ``artgrid <command>: <what went wrong>``, naming the flag or
environment variable to change where there is one; it never prints a traceback for a failure it can name. Raise
:class:`CommandError` from a command's body and let :func:`run` print it and return its code.

Options: build parsers with :func:`parser` and give every option help written with :func:`doc`, which states the
default (and the ``ARTGRID_*`` variable, when the option has one) the same way everywhere::

    p = parser("artgrid cells", "List the cells of the service.")
    p.add_argument("--url", help=doc("service URL", env="ARTGRID_URL", default="http://127.0.0.1:8000"))
    p.add_argument("--timeout", type=float, default=30.0, help=doc("seconds per request"))

``doc`` without ``default=`` shows the option's own default; a switch (``store_true``) shows ``off``.
:func:`undocumented` lists the options of a parser that break this rule (the tests run it on every command). The
cell a command works on is always ``--cell NAME`` (see :func:`add_cell`).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from collections import deque
from collections.abc import Callable
from enum import IntEnum
from pathlib import Path
from typing import Any

__all__ = [
    "DEFAULT_CELL",
    "EXIT_MEANINGS",
    "CommandError",
    "Exit",
    "HelpFormatter",
    "add_cell",
    "add_subcommand",
    "cell_of",
    "doc",
    "one_line",
    "parser",
    "parsers_made",
    "plain_text",
    "run",
    "undocumented",
]


class Exit(IntEnum):
    """The exit codes of every ``artgrid`` command."""

    OK = 0
    FAILED = 1
    USAGE = 2
    UNREACHABLE = 3
    CANNOT_START = 4
    INTERRUPTED = 130


#: What each code means, as the README's exit-code table states it.
EXIT_MEANINGS: dict[Exit, str] = {
    Exit.OK: "success",
    Exit.FAILED: "the service refused the request, an input is unusable, or the work failed (a build aborted)",
    Exit.USAGE: "wrong usage: unknown option, missing or malformed argument, or a bad setting (flag or variable)",
    Exit.UNREACHABLE: "the service, the Zenoh router or the arm could not be reached, or gave no reply in time",
    Exit.CANNOT_START: "cannot run here: a port in use, the data folder unusable or held by another process, "
    "the cells owned by another live instance",
    Exit.INTERRUPTED: "stopped by Ctrl-C before it finished",
}

#: The cell a command works on when ``--cell`` is not given and ``ARTGRID_CELL`` is unset.
DEFAULT_CELL = "default"


class CommandError(Exception):
    """A failure a command reports as one line (``message``) and exits with ``code``."""

    def __init__(self, message: str, code: Exit = Exit.FAILED) -> None:
        super().__init__(message)
        self.message = message
        self.code = code


def plain_text(text: str) -> str:
    """A docstring paragraph for ``--help``: reStructuredText's inline markup (````code````, ``:role:`x```) removed."""
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"\1", text)
    return text.replace("``", "")


def one_line(text: str) -> str:
    """``text`` with every run of whitespace (newlines too) made one space, and without the ``Value error, ``
    prefix pydantic puts before a validator's own words."""
    return re.sub(r"\b(?:Value error|Assertion failed), ", "", " ".join(str(text).split()))


def _shown(value: Any) -> str:
    if value is None:
        return "none"
    if value is True:
        return "on"
    if value is False:
        return "off"
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (list, tuple)):
        return ",".join(str(v) for v in value) if value else "none"
    return str(value)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the description's paragraphs as written and shows defaults as ``on``/``off``/``none``, not Python."""

    def _expand_help(self, action: argparse.Action) -> str:
        saved = action.default
        action.default = _shown(saved)
        try:
            return super()._expand_help(action)
        finally:
            action.default = saved


#: The latest parsers made (a bounded record, so a long-lived process does not grow it without end).
_PARSERS: deque[argparse.ArgumentParser] = deque(maxlen=64)


def parser(prog: str, description: str, epilog: str | None = None, **kwargs: Any) -> argparse.ArgumentParser:
    """An ``argparse`` parser that follows the conventions above (and is seen by :func:`parsers_made`)."""
    p = argparse.ArgumentParser(
        prog=prog, description=description, epilog=epilog, formatter_class=HelpFormatter, **kwargs
    )
    _PARSERS.append(p)
    return p


def add_subcommand(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser], name: str, help: str, description: str = ""
) -> argparse.ArgumentParser:
    """A sub-command's parser (``artgrid experiment paper``) that follows the same conventions as :func:`parser`."""
    p = subparsers.add_parser(name, help=help, description=description or help, formatter_class=HelpFormatter)
    _PARSERS.append(p)
    return p


def parsers_made() -> list[argparse.ArgumentParser]:
    """The latest parsers :func:`parser` made (for the tests that check help texts)."""
    return list(_PARSERS)


def doc(text: str, *, env: str | None = None, default: str | None = None) -> str:
    """Help for an option: ``text (default: D; env VAR)``; ``D`` is the option's own default unless given."""
    shown = "%(default)s" if default is None else default.replace("%", "%%")
    return f"{text} (default: {shown}" + (f"; env {env})" if env else ")")


def add_cell(
    p: argparse.ArgumentParser, *, required: bool = False, positional: bool = False, what: str = ""
) -> None:
    """``--cell NAME``: the one way every command names its cell (default ``$ARTGRID_CELL``, else ``default``).

    ``required`` commands (those that create, replace or delete a whole cell) have no default, so a forgotten
    flag cannot act on the ``default`` cell by surprise. ``positional`` also accepts the name as the command's
    first argument (the older spelling of ``create-cell``, ``delete-cell`` and ``replay``, kept for scripts).
    Read the choice back with :func:`cell_of`.
    """
    text = f"cell name{what}"
    if positional:
        p.add_argument("cell_name", nargs="?", metavar="CELL", help="the cell, as --cell gives it")
    if required:
        either = ", or as the argument CELL" if positional else ""
        p.add_argument("--cell", metavar="NAME", help=f"{text} (required{either})")
    else:
        p.add_argument("--cell", metavar="NAME", help=doc(text, env="ARTGRID_CELL", default=DEFAULT_CELL))
    p.set_defaults(_cell_required=required)


def cell_of(p: argparse.ArgumentParser, args: argparse.Namespace) -> str:
    """The cell :func:`add_cell` options chose; a usage error (exit 2) when a required one is missing or the
    positional name and ``--cell`` disagree."""
    flag, given = args.cell, getattr(args, "cell_name", None)
    if flag and given and flag != given:
        p.error(f"the cell is given twice: {given!r} and --cell {flag!r}")
    name = flag or given
    if name:
        return str(name)
    if getattr(args, "_cell_required", False):
        p.error("name the cell: --cell NAME")
    return os.environ.get("ARTGRID_CELL") or DEFAULT_CELL


def undocumented(p: argparse.ArgumentParser) -> list[str]:
    """The options of ``p`` whose help is missing or states no default (``required`` ones excepted)."""
    bad: list[str] = []
    for action in p._actions:
        if not action.option_strings or isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
            continue
        help_text = action.help or ""
        if action.help is argparse.SUPPRESS:
            continue
        if not help_text.strip() or not ("(default: " in help_text or "(required" in help_text or action.required):
            bad.append(action.option_strings[-1])
    return bad


def run(prog: str, body: Callable[[], int | None]) -> int:
    """Run a command's ``body``: its :class:`CommandError` becomes one line on stderr and its code, Ctrl-C
    becomes :attr:`Exit.INTERRUPTED`, and argparse's own exits (``--help`` 0, usage errors 2) pass through."""
    try:
        return int(body() or 0)
    except CommandError as exc:
        print(f"{prog}: {one_line(exc.message)}", file=sys.stderr)
        return int(exc.code)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else int(Exit.USAGE)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return int(Exit.INTERRUPTED)
