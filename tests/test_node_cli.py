"""`csched-node`: the scheduler node of a bundle alone on a bus, and its twin the plant node (HIL)."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest
from node_pair import run_pair
from test_sil_lockstep import needs_netns

import csched as c
from csched.export import export_policy
from csched.firmware_sim.node_cli import main


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    import torch

    root = tmp_path_factory.mktemp("node")
    torch.manual_seed(5)
    art = c.save_policy(root / "p.pt", c.SchedulerPolicy(), hysteresis=0.25)
    export_policy(art, root / "bundle", "bundle", run_verify=False)
    return root / "bundle"


def _node() -> list[str]:
    return [str(Path(sys.executable).with_name("csched-node"))]


@needs_netns
def test_scheduler_and_plant_nodes_agree_with_the_simulation(bundle):
    plant, stats, err = run_pair(_node(), bundle, ["--n", "3", "--steps", "150"])
    assert plant["agreement"]["exact"] == 3 and plant["agreement"]["outcomes_equal"] == 3
    sent = sum(e["frames"]["sent"] for e in plant["episodes"])
    assert stats["received"] == stats["answered"] == sent and stats["rejected"] == {}
    assert any(json.loads(line).get("status") for line in err if line.startswith("{"))


@needs_netns
def test_scheduler_node_counts_every_defective_frame(bundle):
    plant, stats, _ = run_pair(
        _node(), bundle, ["--n", "2", "--steps", "120", "--fault", "range:at=20,for=5"]
    )
    assert stats["rejected"] == {"range": 2 * 5}  # every out-of-range STATE, none answered
    sent = sum(e["frames"]["sent"] for e in plant["episodes"])
    assert stats["received"] == sent and stats["answered"] == sent - 10


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--interface", "virtual"], "give a BUNDLE directory"),
        (["--interface", "udp_multicast", "{b}"], "loopback-only network namespace"),
        (["--interface", "virtual", "--backend", "torch", "{b}"], "--backend"),
        (["--interface", "virtual", "{b}/manifest.json"], "manifest.json"),
    ],
)
def test_bad_invocations_are_one_line(bundle, capsys, argv, needle):
    if shutil.which("ip") and "udp_multicast" in argv:
        from csched.runtime.can import loopback_only

        if loopback_only():
            pytest.skip("optional: this test runs outside a loopback-only namespace")
    assert main([a.format(b=bundle) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("csched-node: error: ") and needle in err[0]
