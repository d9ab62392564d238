"""Every `csched-<verb>` answers `--help` and refuses bad arguments before the heavy libraries load.

What is measured is the import cost, not the wall clock: each case runs the console-script
function in a fresh interpreter and lists which of torch, numba, onnxruntime, Ray and
matplotlib were imported by the time it returned (none may be: they cost seconds).
"""

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "numba", "onnxruntime", "ray", "matplotlib")
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
"""Every console script of the package, e.g. {"csched-eval": "csched.cli:evaluate"}."""

PROBE = """
import json, sys
from importlib import import_module
module, function = {target!r}.split(":")
sys.argv = [{prog!r}, *{argv!r}]
try:
    status = getattr(import_module(module), function)()
except SystemExit as exc:
    status = exc.code
print(json.dumps({{"status": status, "heavy": sorted(set({heavy!r}) & set(sys.modules))}}))
"""

BAD_INPUT = [
    ("csched-eval", ["vf", "--no-such-flag"]),
    ("csched-eval", ["no-such-policy.pt"]),
    ("csched-eval", ["vf", "--ic", "ics.csv"]),  # an abbreviation of --ics is not --ics
    ("csched-eval", ["vf", "--address", "127.0.0.1:1"]),
    ("csched-eval", ["vf", "--executor", "ray", "--address", "127.0.0.1:1"]),  # no head there
    ("csched-export", ["no-such-policy.pt"]),
    ("csched-export", ["models/cem.pt", "--name", "1bad"]),
    ("csched-run", ["models/cem.pt", "--dur", "1"]),
    ("csched-run", ["models/cem.pt", "--fallback", "XX"]),
    ("csched-sil", ["no-such-policy.pt"]),
    ("csched-sil", ["models/cem.pt", "--fault", "no-such-fault"]),
    ("csched-train", ["cem", "--no-such-flag"]),
    ("csched-sweep", ["no-such-sweep.toml"]),
]


def start(prog: str, argv: list[str]) -> dict:
    """Run `prog`'s console-script function with `argv` in a fresh interpreter."""
    code = PROBE.format(target=SCRIPTS[prog], prog=prog, argv=argv, heavy=HEAVY)
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1]) | {"stderr": out.stderr}


@pytest.mark.parametrize("prog", sorted(SCRIPTS))
def test_help_imports_nothing_heavy(prog):
    result = start(prog, ["--help"])
    assert result["status"] == 0
    assert result["heavy"] == []


@pytest.mark.parametrize(("prog", "argv"), BAD_INPUT, ids=[" ".join(a) for _, a in BAD_INPUT])
def test_bad_input_refused_before_heavy_imports(prog, argv):
    result = start(prog, argv)
    assert result["status"] == 2
    assert result["heavy"] == []
    lines = result["stderr"].strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), result["stderr"]


def test_abbreviated_flag_is_unknown():
    result = start("csched-eval", ["vf", "--ic", "ics.csv"])
    assert "unrecognized arguments: --ic" in result["stderr"]
