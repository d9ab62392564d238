"""The CAN frame codec of the SIL loop, from the shipped DBC `csched/data/csched.dbc` (cantools, strict).

Classic CAN (8 data bytes): every microcontroller CAN peripheral, every adapter and both virtual
buses speak it, and one 8-byte frame holds the whole state at 13 bits per signal. Each frame is
protected AUTOSAR-E2E-profile-1 style: byte 0 is a CRC-8 SAE-J1850 (poly 0x1D) over the frame id
and the payload, bits 8..11 a 4-bit rolling counter. STATE (plant -> scheduler) carries the state
as scaled integers, INDEX (scheduler -> plant) the controller index and the counter it answers,
STATUS (plant heartbeat) the firmware's fault flags and miss counters, EPISODE (plant ->
scheduler, before an episode's first STATE) tells a scheduler with memory (held selection) to
forget it. Frames are bytes here: no python-can (that is `bus`), no node logic (that is `nodes`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import Any

import cantools
import numpy as np

from csched.errors import InputError
from csched.params import CONTROLLERS
from csched.schedulers import Scheduler, reset_memory

STATE_ID, INDEX_ID, STATUS_ID, EPISODE_ID = 0x100, 0x101, 0x102, 0x103
COUNTER_MODULO = 16
STATE_SIGNALS = ("X", "DX", "Theta", "DTheta")
"""STATE signal names in state order (x, dx, theta, dtheta)."""

FRAME_ERROR_KINDS = ("malformed", "crc", "range", "unknown_index")


class FrameError(InputError):
    """A received frame is unusable; `kind` is one of FRAME_ERROR_KINDS (the receiver counts it)."""

    def __init__(self, kind: str, message: str) -> None:
        self.kind = kind
        super().__init__(message)


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8 = _crc8_table()


def crc8_sae_j1850(data: bytes, crc: int = 0xFF) -> int:
    """CRC-8 SAE-J1850: poly 0x1D, init 0xFF, final xor 0xFF (check("123456789") == 0x4B)."""
    for byte in data:
        crc = _CRC8[crc ^ byte]
    return crc ^ 0xFF


def frame_crc(frame_id: int, payload: bytes) -> int:
    """The CRC byte of a frame: over the id (2 bytes, little-endian, as an E2E data id) and bytes 1..."""
    return crc8_sae_j1850(frame_id.to_bytes(2, "little") + bytes(payload[1:]))


def seal(frame_id: int, payload: bytes) -> bytes:
    """`payload` with byte 0 replaced by its CRC."""
    return bytes((frame_crc(frame_id, payload),)) + bytes(payload[1:])


@cache
def database() -> cantools.database.can.Database:
    """The shipped DBC, loaded once with cantools in strict mode."""
    db = cantools.database.can.Database(strict=True)
    db.add_dbc_string(resources.files("csched").joinpath("data/csched.dbc").read_text())
    return db


def message(frame_id: int) -> Any:
    """The cantools message for a frame id."""
    return database().get_message_by_frame_id(frame_id)


@dataclass(frozen=True)
class SignalSpec:
    """A scaled-integer signal: raw * scale = physical, valid in [minimum, maximum]."""

    name: str
    scale: float
    minimum: float
    maximum: float
    bits: int
    unit: str


def state_signals() -> tuple[SignalSpec, ...]:
    """Resolution and range of each STATE signal, read from the DBC (x, dx, theta, dtheta)."""
    msg = message(STATE_ID)
    out = []
    for name in STATE_SIGNALS:
        sig = msg.get_signal_by_name(name)
        out.append(
            SignalSpec(name, sig.scale, sig.minimum, sig.maximum, sig.length, sig.unit or "")
        )
    return tuple(out)


def next_counter(counter: int) -> int:
    """The rolling counter after `counter`."""
    return (counter + 1) % COUNTER_MODULO


def counter_is_stale(counter: int, last: int) -> bool:
    """True when `counter` lies 1..7 steps behind `last` on the 4-bit circle (an old frame);
    0 is a repeat, 1..8 ahead a newer frame (up to 7 frames in between lost or never sent)."""
    return (counter - last) % COUNTER_MODULO > COUNTER_MODULO // 2


def _encode(frame_id: int, values: dict[str, float | int]) -> bytes:
    return seal(frame_id, message(frame_id).encode({"CRC": 0, **values}, strict=True))


def _decode(frame_id: int, data: bytes) -> dict[str, Any]:
    msg = message(frame_id)
    if len(data) != msg.length:
        raise FrameError(
            "malformed", f"{msg.name} frame has {len(data)} bytes, expected {msg.length}"
        )
    data = bytes(data)
    if data[0] != frame_crc(frame_id, data):
        raise FrameError("crc", f"{msg.name} frame fails its CRC-8 check")
    values: dict[str, Any] = msg.decode(
        data, decode_choices=False, allow_truncated=False, allow_excess=False
    )
    for sig in msg.signals:
        value = values[sig.name]
        if not sig.minimum <= value <= sig.maximum:
            kind = "unknown_index" if sig.name == "Index" else "range"
            raise FrameError(
                kind,
                f"{msg.name}.{sig.name} = {value} outside [{sig.minimum}, {sig.maximum}]",
            )
    return values


def encode_state(counter: int, state: np.ndarray) -> bytes:
    """STATE payload for one state (x, dx, theta, dtheta); InputError if not finite or out of range."""
    values = [float(v) for v in np.asarray(state, dtype=np.float64).reshape(4)]
    if not all(np.isfinite(values)):
        raise InputError(f"state {values} is not finite and cannot be sent")
    try:
        return _encode(
            STATE_ID, {"Counter": counter, **dict(zip(STATE_SIGNALS, values, strict=True))}
        )
    except cantools.database.EncodeError as exc:
        raise InputError(f"state cannot be sent: {exc}") from None


def decode_state(data: bytes) -> tuple[int, np.ndarray]:
    """(counter, state (4,)) from a STATE payload; FrameError on any defect."""
    values = _decode(STATE_ID, data)
    return int(values["Counter"]), np.array([values[n] for n in STATE_SIGNALS], dtype=np.float64)


def encode_episode(counter: int) -> bytes:
    """EPISODE payload: a new episode starts with the STATE frame of this `counter`."""
    return _encode(EPISODE_ID, {"Counter": counter})


def decode_episode(data: bytes) -> int:
    """The counter of an EPISODE payload; FrameError on any defect."""
    return int(_decode(EPISODE_ID, data)["Counter"])


@dataclass(frozen=True)
class IndexFrame:
    """A decoded INDEX frame."""

    counter: int
    index: int
    compute_us: int


def encode_index(counter: int, index: int, compute_us: int = 0) -> bytes:
    """INDEX payload answering STATE `counter`; InputError for an index outside 0..2."""
    if index not in range(len(CONTROLLERS)):
        raise InputError(f"controller index must be 0..{len(CONTROLLERS) - 1}, got {index}")
    return _encode(
        INDEX_ID,
        {"Counter": counter, "Index": int(index), "ComputeUs": min(max(int(compute_us), 0), 65535)},
    )


def decode_index(data: bytes) -> IndexFrame:
    """An INDEX payload decoded and checked (CRC, length, index in 0..2); FrameError otherwise."""
    v = _decode(INDEX_ID, data)
    return IndexFrame(int(v["Counter"]), int(v["Index"]), int(v["ComputeUs"]))


@dataclass(frozen=True)
class Status:
    """The firmware heartbeat (STATUS frame); counters saturate at their field width."""

    counter: int
    fallback: bool
    holding: bool
    sensor_fault: bool
    active_index: int
    consecutive_misses: int
    misses: int
    rejected: int


_STATUS_FIELDS = {
    "Fallback": "fallback",
    "Holding": "holding",
    "SensorFault": "sensor_fault",
    "ActiveIndex": "active_index",
    "ConsecutiveMisses": "consecutive_misses",
    "Misses": "misses",
    "Rejected": "rejected",
}


def encode_status(status: Status) -> bytes:
    """STATUS payload; counters are saturated to their field width."""
    values: dict[str, float | int] = {"Counter": status.counter}
    msg = message(STATUS_ID)
    for sig_name, attr in _STATUS_FIELDS.items():
        sig = msg.get_signal_by_name(sig_name)
        values[sig_name] = min(int(getattr(status, attr)), int(sig.maximum))
    return _encode(STATUS_ID, values)


def decode_status(data: bytes) -> Status:
    """A STATUS payload decoded and checked; FrameError otherwise."""
    v = _decode(STATUS_ID, data)
    return Status(
        counter=int(v["Counter"]),
        fallback=bool(v["Fallback"]),
        holding=bool(v["Holding"]),
        sensor_fault=bool(v["SensorFault"]),
        active_index=int(v["ActiveIndex"]),
        consecutive_misses=int(v["ConsecutiveMisses"]),
        misses=int(v["Misses"]),
        rejected=int(v["Rejected"]),
    )


def encode_state_raw(counter: int, raw: tuple[int, int, int, int]) -> bytes:
    """A sealed STATE payload from raw integers, unchecked: for fault injection and tests only."""
    values = {"CRC": 0, "Counter": counter, **dict(zip(STATE_SIGNALS, raw, strict=True))}
    return seal(STATE_ID, message(STATE_ID).encode(values, scaling=False, strict=False))


def quantise(states: np.ndarray) -> np.ndarray:
    """States (N, 4) as the scheduler decodes them from STATE frames (exactly, vectorised).

    Matches cantools: raw = round-half-even(value / scale), physical = raw * scale + 0.0.
    """
    arr = np.asarray(states, dtype=np.float64)
    scales = np.array([s.scale for s in state_signals()])
    quantised: np.ndarray = np.round(arr / scales) * scales + 0.0
    return quantised


class QuantisedScheduler:
    """`scheduler` fed with frame-quantised states: the pure simulation of what SIL computes."""

    def __init__(self, scheduler: Scheduler) -> None:
        self.inner = scheduler
        self.name = f"{scheduler.name}+frames"
        self.action_kind = scheduler.action_kind

    def reset(self) -> None:
        """Reset the wrapped scheduler when it has memory (held selection)."""
        reset_memory(self.inner)

    def __call__(self, states: np.ndarray) -> np.ndarray:
        return self.inner(quantise(states))
