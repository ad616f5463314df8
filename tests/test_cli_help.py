"""Every command's ``--help`` prints its usage (argparse formats help strings lazily: a
stray ``%`` in one subcommand's help broke ``firmware-sim --help`` for all of them)."""

from __future__ import annotations

import argparse

import pytest

from corrmeas import cli as corrmeas_cli
from firmware_sim import cli as sim_cli


def _commands(parser: argparse.ArgumentParser) -> list[list[str]]:
    """``[]`` and ``[name]`` for each subcommand of ``parser``."""
    out: list[list[str]] = [[]]
    for action in parser._actions:  # argparse keeps its subparsers only here
        if isinstance(action, argparse._SubParsersAction):
            out += [[name] for name in action.choices]
    return out


@pytest.mark.parametrize(("module", "prog"), [(corrmeas_cli, "corrmeas"),
                                               (sim_cli, "firmware-sim")])
def test_every_help_prints_its_usage(module, prog, capsys):
    commands = _commands(module.build_parser())
    assert len(commands) > 3  # the top level and its subcommands
    for cmd in commands:
        with pytest.raises(SystemExit) as done:
            module.build_parser().parse_args([*cmd, "--help"])
        assert done.value.code == 0, cmd
        text = capsys.readouterr().out
        assert text.startswith(f"usage: {' '.join([prog, *cmd]) if cmd else prog}"), cmd
