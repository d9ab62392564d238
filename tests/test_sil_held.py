"""SIL and PIL with held selection (models/dagger.pt at a hysteresis margin of 0.25): the
scheduler forgets its held index on each EPISODE frame, so every run agrees exactly with
`c.rollout` of the held scheduler (without the reset, episode 1 diverges at its first step)."""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np
import pytest
from held_policy import held_policy, held_rollout
from test_sil_lockstep import needs_netns

import csched as c
from csched.export.cortexm import missing_tools
from csched.firmware_sim import FirmwareConfig, SilOptions, run_sil
from csched.firmware_sim.compare import decision_gap
from csched.firmware_sim.pil import BACKEND, pil_bus
from csched.runtime.can import (
    EPISODE_ID,
    STATE_ID,
    CanPort,
    SchedulerNode,
    encode_episode,
    encode_state,
    frame,
    make_config,
)

ICS = c.benchmark_ics()[:4]  # episodes 1 and 3 switch; 24 of their steps hold


@pytest.fixture(scope="module")
def policy(tmp_path_factory) -> Path:
    path = held_policy(tmp_path_factory.mktemp("held"))
    assert held_rollout(c.load_policy(path), len(ICS))[1] > 10
    return path


def _exact(options: SilOptions, policy: Path) -> dict:
    report = run_sil(policy, ICS, options).to_dict()
    assert report["error"] is None and report["complete"], report["error"]
    a = report["agreement_with_sim"]
    assert a["exact"] == a["outcomes_equal"] == len(ICS), a
    assert a["quantisation_flips"] == a["unexplained"] == a["near_ties"] == 0
    return report


@pytest.mark.parametrize("backend", ["torch", "c"])
def test_virtual_sil_agrees_exactly_with_the_held_rollout(policy, backend):
    _exact(SilOptions(make_config("virtual", f"test-{uuid.uuid4().hex}"), backend=backend), policy)


@needs_netns
def test_udp_multicast_sil_agrees_exactly_with_the_held_rollout(policy):
    _exact(SilOptions(make_config("udp_multicast"), netns=True, backend="onnx"), policy)


@pytest.mark.needs_tool
@pytest.mark.skipif(bool(missing_tools()), reason=f"needs {', '.join(missing_tools())}")
def test_pil_firmware_holds_and_agrees_exactly_with_the_held_rollout(policy, tmp_path):
    fw = FirmwareConfig(reply_timeout_s=5.0)
    options = SilOptions(pil_bus(), backend=BACKEND, firmware=fw, backend_options={})
    report = _exact(options, policy)
    assert report["scheduler"]["answered"] == report["frames"]["sent"]


class _Recorder:
    name = "recorder"

    def __init__(self) -> None:
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def select(self, state) -> int:
        return c.VF


def test_the_scheduler_node_resets_its_backend_on_a_valid_episode_frame():
    sent: list = []

    class Sink:
        def send(self, msg):
            sent.append(msg)

    backend = _Recorder()
    node = SchedulerNode(CanPort(Sink()), backend)  # type: ignore[arg-type]
    assert EPISODE_ID in node.RECEIVE_IDS and STATE_ID in node.RECEIVE_IDS
    good = encode_episode(3)
    node.handle(frame(EPISODE_ID, good))
    assert backend.resets == 1 and node.stats.received == 0 and not sent
    node.handle(frame(EPISODE_ID, bytes((good[0] ^ 0x40, good[1]))))  # a corrupt one
    node.handle(frame(EPISODE_ID, good + b"\x00"))  # a malformed one
    assert backend.resets == 1 and dict(node.stats.rejected) == {"crc": 1, "malformed": 1}
    node.handle(frame(STATE_ID, encode_state(3, np.zeros(4))))
    assert node.stats.answered == 1 and backend.resets == 1


def test_the_decision_gap_is_the_distance_to_the_held_rules_boundary():
    z = np.array([1.0, 0.9, 0.2], np.float32)
    top_two = float(z[0] - z[1])
    assert decision_gap(z, c.NO_INDEX, 0.25) == decision_gap(z, 1, 0.0) == top_two
    assert decision_gap(z, 1, 0.25) == pytest.approx(0.15)  # VF held: SM leads by 0.1 < 0.25
    assert decision_gap(z, 2, 0.25) == pytest.approx(min(0.8 - 0.25, 0.1))  # switched to 0
    assert decision_gap(z, 0, 0.25) == pytest.approx(0.25 + 0.1)  # the running one leads


@pytest.mark.parametrize("fault", ["drop:p=0.5", "delay:p=0.5", "nan:at=30,for=20"])
def test_faults_on_a_held_scheduler_are_named_never_unexplained(policy, fault):
    """A lost answer or an invalid state makes the plant hold while the scheduler keeps its own
    memory: every divergence from the held rollout is put down to the fault."""
    options = SilOptions(make_config("virtual", f"test-{uuid.uuid4().hex}"), backend="c",
                         faults=fault, seed=3)  # fmt: skip
    report = run_sil(policy, ICS, options).to_dict()
    assert report["error"] is None and report["complete"], report["error"]
    assert sum(report["fault_counts"].values()) > 0
    a = report["agreement_with_sim"]
    assert a["unexplained"] == 0 and a["near_ties"] == 0, a
    assert a["exact"] + a["fault_divergences"] + a["quantisation_flips"] == len(ICS), a
    assert a["fault_divergences"] >= 1, a
