"""Every numeric flag of every command (the console scripts in pyproject) refuses NaN and ±inf
in the parser: one `csched-<verb>: error: argument FLAG: ...` line and exit 2, before any work
(the flags are read from each command's own parser, so a new plain-`float` flag fails here)."""

from __future__ import annotations

import argparse
import importlib
import tomllib
from pathlib import Path

import pytest

COMMANDS = {
    "csched-train": "csched.trainer.cli",
    "csched-eval": "csched.evaluation.cli",
    "csched-export": "csched.export.cli",
    "csched-run": "csched.runtime.cli",
    "csched-sil": "csched.firmware_sim.cli",
    "csched-sweep": "csched.trainer.sweep.cli",
    "csched-node": "csched.firmware_sim.node_cli",
}
PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"
NUMBER_TYPES = {"number", "integer", "float", "int"}
"""`type` names of numeric flags: the bounded types of `csched.cli` and the plain builtins."""
NON_FINITE = ["nan", "inf", "-inf"]


def _numeric_flags(module: str) -> list[str]:
    parser: argparse.ArgumentParser = importlib.import_module(module)._parser()
    return [
        action.option_strings[-1]
        for action in parser._actions
        if action.option_strings and getattr(action.type, "__name__", None) in NUMBER_TYPES
    ]


CASES = [(prog, flag) for prog, module in COMMANDS.items() for flag in _numeric_flags(module)]


def test_every_command_is_covered_and_has_numeric_flags_found():
    scripts = tomllib.loads(PYPROJECT.read_text())["project"]["scripts"]
    assert set(COMMANDS) == set(scripts), set(scripts) ^ set(COMMANDS)
    found = {prog for prog, _ in CASES}
    assert found == set(COMMANDS), set(COMMANDS) - found


@pytest.mark.parametrize("value", NON_FINITE)
@pytest.mark.parametrize(("prog", "flag"), CASES, ids=[f"{p}{f}" for p, f in CASES])
def test_a_non_finite_number_is_one_line_and_exit_2(prog, flag, value, capsys):
    main = importlib.import_module(COMMANDS[prog]).main
    assert main([f"{flag}={value}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"{prog}: error: argument {flag}: "), err[0]
    assert value in err[0]  # the message quotes what was given
