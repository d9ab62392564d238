"""The base distribution deploys: the wheel installed without extras into a fresh venv runs a
bundle with csched-run (C and ONNX) and csched-node against csched-node --plant, equal to the
simulation, while `import torch` fails there."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from node_pair import run_pair
from test_sil_lockstep import needs_netns

import csched as c
from csched.export import export_policy

ROOT = Path(__file__).resolve().parents[1]
EPISODES = 5


def _run(cmd: list[str], timeout: float = 900, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kwargs)


def _size_mib(path: Path) -> float:
    out = _run(["du", "-sk", str(path)]).stdout.split()[0]
    return int(out) / 1024


@pytest.mark.slow
@needs_netns
def test_base_install_runs_a_bundle_without_torch(tmp_path):
    torch.manual_seed(7)
    art = c.save_policy(tmp_path / "p.pt", c.SchedulerPolicy(), hysteresis=0.25)
    bundle = tmp_path / "bundle"
    assert export_policy(art, bundle, "bundle", n_states=1000, target=False).passed
    wheels = tmp_path / "wheels"
    built = _run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels), str(ROOT)]
    )
    assert built.returncode == 0, built.stderr
    (wheel,) = wheels.glob("csched-*.whl")
    venv = tmp_path / "deploy"
    assert _run([sys.executable, "-m", "venv", str(venv)]).returncode == 0
    bin_dir = venv / "bin"
    installed = _run([str(bin_dir / "python"), "-m", "pip", "install", "-q", str(wheel)])
    assert installed.returncode == 0, installed.stderr
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    no_torch = _run([str(bin_dir / "python"), "-c", "import torch"], env=env, cwd=tmp_path)
    assert no_torch.returncode != 0 and "No module named 'torch'" in no_torch.stderr
    for backend in ("c", "onnx"):
        run = _run(
            [str(bin_dir / "csched-run"), str(bundle), "--backend", backend, "--duration", "5"],
            env=env,
            cwd=tmp_path,
        )
        assert run.returncode == 0, run.stderr
        assert "stopped  completed" in run.stdout
    export = _run([str(bin_dir / "csched-export"), str(art.path)], env=env, cwd=tmp_path)
    assert export.returncode == 2
    assert export.stderr.strip().splitlines() == [
        "csched-export: error: this needs csched's training side (module 'torch' is not "
        "installed): pip install 'csched[train]'"
    ]
    plant, stats, _ = run_pair(
        [str(bin_dir / "csched-node")], bundle, ["--n", str(EPISODES)], env=env
    )
    sim = c.rollout(c.benchmark_ics()[:EPISODES], art.scheduler(), None, art.plant, art.gains)
    assert [e["failed"] for e in plant["episodes"]] == [bool(f) for f in sim.failed]
    assert [e["length"] for e in plant["episodes"]] == [int(n) for n in sim.length]
    assert plant["agreement"]["exact"] == EPISODES
    assert stats["answered"] == sum(e["frames"]["sent"] for e in plant["episodes"])
    full = Path(sys.executable).parents[1]
    print(f"\ninstall size: base {_size_mib(venv):.0f} MiB, full (dev) {_size_mib(full):.0f} MiB")
