"""The command line is a contract: every command and option of ``tests/cli_contract.json`` (the
parsers' commands, options and positionals), each command's ``--help``, and the commands and
options the README's command table names."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from firmware_model.cli.hilkit import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
CONTRACT = json.loads((Path(__file__).with_name("cli_contract.json")).read_text())


def _parsers(p, path=("hilkit",)):
    """(command path, parser) of every parser under ``p``."""
    yield " ".join(path), p
    for a in p._actions:
        if a.__class__.__name__ == "_SubParsersAction":
            for name, sp in a.choices.items():
                yield from _parsers(sp, (*path, name))


def _shape(p) -> dict:
    return {
        "options": sorted(s for a in p._actions for s in a.option_strings),
        "positionals": [
            a.dest for a in p._actions if not a.option_strings and a.__class__.__name__ != "_SubParsersAction"
        ],
    }


PARSERS = dict(_parsers(build_parser()))


def test_commands_and_options_are_the_contract():
    """A command or option removed or renamed breaks scripts: only additions, made here too."""
    assert {path: _shape(p) for path, p in PARSERS.items()} == CONTRACT


@pytest.mark.parametrize("path", sorted(PARSERS))
def test_help_of_every_command(path, capsys):
    with pytest.raises(SystemExit) as e:
        main([*path.split()[1:], "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: {path}") and "-h, --help" in out


def _readme_table() -> list[str]:
    text = (ROOT / "README.md").read_text()
    table = text.split("## Commands", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^\| `(hilkit [^`]+)` \|", table, flags=re.M)


def test_readme_command_table_names_real_commands_and_options():
    rows = _readme_table()
    assert len(rows) >= 10
    for row in rows:
        words = row.replace("\\|", "|").split()
        path = ["hilkit"]
        for w in words[1:]:  # the longest prefix of plain words that is a command
            alternatives = w.split("|")
            if " ".join([*path, alternatives[0]]) in PARSERS:
                path.append(alternatives[0])
                for alt in alternatives[1:]:
                    assert " ".join([*path[:-1], alt]) in PARSERS, (row, alt)
            else:
                break
        assert len(path) > 1, row
        options = set(PARSERS[" ".join(path)]._option_string_actions)
        named = re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", row)
        for opt in named:
            assert opt in options, (row, opt)
