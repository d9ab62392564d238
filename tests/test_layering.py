"""Dependencies point one way: core <- trainer, export, runtime <- firmware_sim; no SB3 on a target."""

import json
import subprocess
import sys

import pytest

PROBE = """
import importlib, json, pkgutil, sys
for pkg in {packages!r}:
    mod = importlib.import_module(pkg)
    for info in pkgutil.iter_modules(mod.__path__, pkg + "."):
        importlib.import_module(info.name)
print(json.dumps(sorted(sys.modules)))
"""


def loaded_after_importing(*packages: str) -> set[str]:
    """Every module loaded by importing all modules of `packages`, in a fresh interpreter."""
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(packages=packages)],
        capture_output=True, text=True, check=True, timeout=120,
    )  # fmt: skip
    return set(json.loads(out.stdout))


def test_core_imports_no_other_csched_package():
    mods = loaded_after_importing("csched")
    assert not {
        m
        for m in mods
        if m.split(".")[:2]
        in (["csched", p] for p in ("trainer", "export", "runtime", "firmware_sim"))
    }
    assert "stable_baselines3" not in mods and "gymnasium" not in mods


@pytest.mark.parametrize("package", ["csched.export", "csched.runtime", "csched.firmware_sim"])
def test_deployment_side_never_imports_the_trainer(package):
    mods = loaded_after_importing(package)
    assert not {m for m in mods if m.startswith("csched.trainer")}
    assert "stable_baselines3" not in mods and "gymnasium" not in mods
