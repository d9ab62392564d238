"""SIL fault injection on the virtual bus: each fault ends in its documented safe behaviour,
with exactly the counters the injector reports."""

from __future__ import annotations

import threading
import uuid

import numpy as np
import pytest

import csched as c
from csched.firmware_sim import (
    FaultInjector,
    FirmwareConfig,
    PlantNode,
    SilOptions,
    parse_faults,
    run_sil,
)
from csched.runtime.can import CanPort, SchedulerNode, frame, make_config, open_port
from csched.runtime.can import codec as f

STEPS = 60
N_FALLBACK = 5


def sil(policy_file, fault: str, reply_timeout: float = 0.5, seed: int = 1) -> dict:
    ics = c.benchmark_ics(3)[1:3]  # two episodes that survive the untrained policy's 60 steps
    fw = FirmwareConfig(steps=STEPS, reply_timeout_s=reply_timeout, fallback_after=N_FALLBACK)
    bus = make_config("virtual", f"test-{uuid.uuid4().hex}")
    report = run_sil(policy_file, ics, SilOptions(bus, firmware=fw, faults=fault, seed=seed))
    assert report.error is None
    return report.to_dict()


def test_no_fault_every_state_is_answered(policy_file):
    d = sil(policy_file, "")
    assert d["frames"] == {
        "sent": 2 * STEPS,
        "received": 2 * STEPS,
        "lost": 0,
        "late": 0,
        "rejected": 0,
        "rejected_by_kind": dict.fromkeys(d["frames"]["rejected_by_kind"], 0),
    }
    assert d["deadline_misses"] == 0 and d["fallbacks"] == 0
    assert d["scheduler"]["answered"] == 2 * STEPS


def test_dropped_index_frames_are_lost_and_held(policy_file):
    d = sil(policy_file, "drop:p=0.3")
    drops = d["fault_counts"]["drop"]
    assert drops > 10
    assert d["frames"]["lost"] == drops == d["deadline_misses"]
    assert d["frames"]["rejected"] == 0


def test_delayed_index_frames_arrive_late_and_are_rejected(policy_file):
    d = sil(policy_file, "delay:p=0.2")
    delays = d["fault_counts"]["delay"]
    assert delays > 10
    assert d["frames"]["late"] == delays == d["frames"]["rejected_by_kind"]["late"]
    assert d["frames"]["lost"] == 0 and d["deadline_misses"] == delays


def test_corrupted_crc_is_rejected(policy_file):
    d = sil(policy_file, "crc:p=0.2")
    n = d["fault_counts"]["crc"]
    assert n > 10
    assert d["frames"]["rejected_by_kind"]["crc"] == n == d["frames"]["lost"]
    assert d["deadline_misses"] == n


def test_repeated_counter_is_rejected(policy_file):
    d = sil(policy_file, "repeat:p=0.2")
    n = d["fault_counts"]["repeat"]
    assert n > 10
    assert d["frames"]["rejected_by_kind"]["repeated"] == n == d["frames"]["lost"]
    assert d["deadline_misses"] == n


def test_nan_sensor_reading_is_not_sent_and_held(policy_file):
    d = sil(policy_file, "nan:at=10,for=3")
    assert d["fault_counts"]["nan"] == 6 == d["invalid_states"] == d["deadline_misses"]
    assert d["frames"]["sent"] == 2 * (STEPS - 3) and d["frames"]["lost"] == 0
    assert d["fallbacks"] == 0  # 3 misses < N
    for e in d["per_episode"]:
        assert e["invalid_states"] == 3


def test_out_of_range_state_is_rejected_by_the_scheduler(policy_file):
    d = sil(policy_file, "range:at=10,for=3", reply_timeout=0.3)
    assert d["fault_counts"]["range"] == 6
    assert d["scheduler"]["rejected"] == {"range": 6}
    assert d["frames"]["lost"] == 6 == d["deadline_misses"]


def test_bus_silence_latches_the_safe_controller(policy_file):
    d = sil(policy_file, "silence:at=10,for=20")
    assert d["fallbacks"] == 2
    for e in d["per_episode"]:
        assert e["fallback_step"] == 10 + N_FALLBACK - 1
        assert e["misses"] == N_FALLBACK
    assert d["fault_counts"]["silence"] == 2 * 20


def test_killed_scheduler_falls_back_in_every_later_episode(policy_file):
    d = sil(policy_file, "kill:at=10", reply_timeout=0.3)
    first, second = d["per_episode"]
    assert first["fallback_step"] == 10 + N_FALLBACK - 1
    assert first["frames"]["accepted"] == 10
    assert second["fallback_step"] == N_FALLBACK - 1 and second["frames"]["accepted"] == 0
    assert d["fault_counts"]["kill"] == 1 and d["scheduler_exit"] != 0


def test_faults_are_deterministic_for_a_seed(policy_file):
    a = sil(policy_file, "drop:p=0.2;crc:p=0.1", seed=7)
    b = sil(policy_file, "drop:p=0.2;crc:p=0.1", seed=7)

    def strip(d):
        return [{k: v for k, v in e.items() if k != "rtt_us"} for e in d["per_episode"]]

    assert strip(a) == strip(b)
    assert a["fault_counts"] == b["fault_counts"]


@pytest.mark.parametrize(
    "spec",
    ["drop", "drop:p=2", "flood:p=0.1", "nan:at=-1", "kill:p=0.5", "delay:p=x", "silence:for=0"],
)
def test_bad_fault_specs_are_refused(spec):
    with pytest.raises(c.ConfigError):
        parse_faults(spec)


def _responder(port: CanPort, stop: threading.Event, payload_for) -> threading.Thread:
    """A stand-in scheduler answering each STATE with `payload_for(counter)` raw bytes."""

    def run() -> None:
        while not stop.is_set():
            msg = port.recv(0.05)
            if msg is not None:
                counter = msg.data[1] & 0x0F
                port.send(f.INDEX_ID, payload_for(counter))

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


@pytest.mark.parametrize(
    ("payload_for", "kind"),
    [
        (lambda k: f.seal(f.INDEX_ID, bytes([0, k | 7 << 4, 0, 0])), "unknown_index"),
        (lambda k: f.encode_index(k, 1)[:3], "malformed"),
    ],
)
def test_plant_rejects_bad_index_frames_and_falls_back(payload_for, kind):
    cfg = make_config("virtual", f"test-{uuid.uuid4().hex}")
    sched_port, plant_port = open_port(cfg, (f.STATE_ID,)), open_port(cfg, (f.INDEX_ID,))
    stop = threading.Event()
    thread = _responder(sched_port, stop, payload_for)
    try:
        node = PlantNode(plant_port, FirmwareConfig(steps=20, reply_timeout_s=0.05))
        rec = node.run_episode(0, np.array([0.0, 0.0, 0.05, 0.0]))
    finally:
        stop.set()
        thread.join(2)
        sched_port.shutdown()
        plant_port.shutdown()
    assert rec.rejected[kind] == rec.sent == N_FALLBACK and rec.accepted == 0
    assert rec.fallback_step == N_FALLBACK - 1
    assert rec.sources == "h" * (N_FALLBACK - 1) + "f" * (20 - N_FALLBACK + 1)
    assert set(rec.indices) == {c.VF}


def test_scheduler_node_counts_backend_errors_and_bad_states():
    class Broken:
        name = "broken"

        def __init__(self, answer):
            self.answer = answer

        def select(self, state):
            if self.answer is None:
                raise RuntimeError("backend down")
            return self.answer

    sent: list = []

    class Sink:
        def send(self, msg):
            sent.append(msg)

    sink = CanPort(Sink())  # type: ignore[arg-type]
    for answer in (None, 3):  # an exception, then an index the frame cannot carry
        node = SchedulerNode(sink, Broken(answer))
        node.handle(frame(f.STATE_ID, f.encode_state(1, np.zeros(4))))
        assert node.stats.backend_errors == 1 and node.stats.answered == 0
    node = SchedulerNode(sink, Broken(2))
    node.handle(frame(f.STATE_ID, b"\x00" + f.encode_state(1, np.zeros(4))[1:]))
    node.handle(frame(f.STATE_ID, f.encode_state_raw(2, (0, 0, 4095, 0))))
    node.handle(frame(f.STATUS_ID, bytes(8)))  # not for the scheduler: ignored
    assert dict(node.stats.rejected) == {"crc": 1, "range": 1} and node.stats.received == 2
    node.handle(frame(f.STATE_ID, f.encode_state(5, np.zeros(4))))
    answer = f.decode_index(bytes(sent[-1].data))
    assert node.stats.answered == 1 and (answer.counter, answer.index) == (5, 2)


def test_scheduler_node_answers_newer_counters_only_and_resyncs_on_episode():
    """A repeat of the counter answered last is `repeated`, an older one (1..7 behind) `stale`;
    neither reaches the backend; up to 8 ahead (lost frames) is answered; EPISODE resyncs."""
    seen: list = []

    class Recorder:
        name = "recorder"

        def select(self, state):
            seen.append(float(state[0]))
            return c.LQR

    sink = CanPort(type("Sink", (), {"send": lambda self, msg: None})())  # type: ignore[arg-type]
    node = SchedulerNode(sink, Recorder())

    def state(counter: int, x: float) -> None:
        node.handle(frame(f.STATE_ID, f.encode_state(counter, np.array([x, 0.0, 0.0, 0.0]))))

    for counter, x in ((14, 0.1), (14, 0.2), (7, 0.3), (15, 0.4), (7, 0.5), (0, 0.6)):
        state(counter, x)  # 14 first; repeat; 7 behind; 1 ahead; 8 ahead; 9 ahead = 7 behind
    assert seen == pytest.approx([0.1, 0.4, 0.5], abs=1e-3) and dict(node.stats.rejected) == {
        "repeated": 1,
        "stale": 2,
    }
    assert [f.counter_is_stale(k, 7) for k in (7, 0, 15, 8, 6)] == [False, True, False, False, True]
    node.handle(frame(f.EPISODE_ID, f.encode_episode(3)))  # the episode starts at counter 3
    state(3, 0.7)
    state(2, 0.8)  # behind the episode's first STATE
    assert len(seen) == 4 and node.stats.rejected["stale"] == 3  # 3 answered, 2 not


def test_status_heartbeat_carries_the_firmware_flags():
    class Lqr:
        name = "lqr"

        def select(self, state):
            return c.LQR

    cfg = make_config("virtual", f"test-{uuid.uuid4().hex}")
    sched_port, plant_port = open_port(cfg, (f.STATE_ID,)), open_port(cfg, (f.INDEX_ID,))
    monitor = open_port(cfg, (f.STATUS_ID,))
    stop = threading.Event()
    node = SchedulerNode(sched_port, Lqr())
    thread = threading.Thread(target=node.serve, args=(stop,), daemon=True)
    thread.start()
    faults = FaultInjector(parse_faults("nan:at=3,for=1;silence:at=6,for=10"))
    try:
        plant = PlantNode(
            plant_port, FirmwareConfig(steps=12, reply_timeout_s=0.5), injector=faults
        )
        rec = plant.run_episode(0, np.array([0.0, 0.0, 0.05, 0.0]))
        statuses = []
        while (msg := monitor.recv(0.2)) is not None:
            statuses.append(f.decode_status(bytes(msg.data)))
    finally:
        stop.set()
        thread.join(2)
        for port in (sched_port, plant_port, monitor):
            port.shutdown()
    assert rec.sources == "aaahaa" + "hhhh" + "ff"
    # silent periods send no STATUS either: steps 0..5 only
    assert [s.sensor_fault for s in statuses] == [False, False, False, True, False, False]
    assert [s.holding for s in statuses] == [False, False, False, True, False, False]
    assert [s.active_index for s in statuses] == [c.LQR] * 6 and not any(
        s.fallback for s in statuses
    )
    assert statuses[3].misses == 1 and statuses[3].consecutive_misses == 1
