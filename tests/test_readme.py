"""The README is the front door: its two set-up commands exist, CI runs the test command verbatim, and the
commands it tells people to type are real."""

from __future__ import annotations

import re
from pathlib import Path

from client.cli import COMMANDS

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _setup_commands() -> list[str]:
    section = README.split("## Set-up: two commands", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```sh\n(.*?)\n```", section, flags=re.S)


def test_two_setup_commands() -> None:
    commands = _setup_commands()
    assert len(commands) == 2, commands
    serve, test = commands
    assert "pip install" in serve and "artgrid serve" in serve
    assert "'.[test]'" in test and "pytest" in test


def test_ci_runs_the_readme_test_command_verbatim() -> None:
    ci = (ROOT / ".ci" / "run").read_text()
    test_command = _setup_commands()[1]
    assert test_command in ci.splitlines(), "the README's test command is not a line of .ci/run"


def test_every_artgrid_command_in_the_readme_exists() -> None:
    blocks = "\n".join(re.findall(r"```(?:sh|bash|console)\n(.*?)```", README, flags=re.S))
    used = set(re.findall(r"(?:^|[\s;&|(])artgrid ([a-z][a-z-]*)", blocks, flags=re.M))
    assert used, "the README shows no artgrid commands"
    assert used <= set(COMMANDS), used - set(COMMANDS)


def test_every_subcommand_resolves_to_its_function() -> None:
    import importlib

    for name, (target, _) in COMMANDS.items():
        module, _, attr = target.partition(":")
        assert callable(getattr(importlib.import_module(module), attr)), name


def test_every_error_code_is_in_the_readme() -> None:
    from schemas.errors import ERRORS

    missing = [code for code in ERRORS if f"`{code}`" not in README]
    assert not missing, f"error codes the README does not list: {missing}"
