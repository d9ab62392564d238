"""The CAN stack of the SIL loop, in three layers that import only downwards:

- `codec`: the frames as bytes, from the shipped DBC (`csched/data/csched.dbc`): CRC-8, the
  rolling counter, strict encode/decode, `quantise` (what the scheduler decodes);
- `bus`: python-can by interface name (socketcan, udp_multicast, virtual, slcan, or one added
  with `register_interface`) and `CanPort`, a node's end of the bus; `trace` writes what a
  port sees in the formats of standard CAN tools;
- `nodes`: the scheduler node, which answers every STATE frame with an INDEX frame and resets
  its backend on every EPISODE frame.

    port = open_port(make_config("virtual", "demo"), SchedulerNode.RECEIVE_IDS)
    SchedulerNode(port, make_backend("c", "models/cem.pt")).serve(stop_event)
"""

from .bus import (
    BusConfig,
    CanPort,
    Interface,
    default_config,
    frame,
    has_vcan,
    interface,
    interface_names,
    loopback_only,
    make_config,
    open_bus,
    open_port,
    options_without_vcan,
    register_interface,
)
from .codec import (
    COUNTER_MODULO,
    EPISODE_ID,
    FRAME_ERROR_KINDS,
    INDEX_ID,
    STATE_ID,
    STATE_SIGNALS,
    STATUS_ID,
    FrameError,
    IndexFrame,
    QuantisedScheduler,
    SignalSpec,
    Status,
    counter_is_stale,
    crc8_sae_j1850,
    database,
    decode_episode,
    decode_index,
    decode_state,
    decode_status,
    encode_episode,
    encode_index,
    encode_state,
    encode_state_raw,
    encode_status,
    frame_crc,
    message,
    next_counter,
    quantise,
    seal,
    state_signals,
)
from .nodes import NodeStats, SchedulerNode
from .trace import TRACE_WRITERS, BusTrace, check_trace_path, partial_path

__all__ = [
    "COUNTER_MODULO",
    "EPISODE_ID",
    "FRAME_ERROR_KINDS",
    "INDEX_ID",
    "STATE_ID",
    "STATE_SIGNALS",
    "STATUS_ID",
    "TRACE_WRITERS",
    "BusConfig",
    "BusTrace",
    "CanPort",
    "FrameError",
    "IndexFrame",
    "Interface",
    "NodeStats",
    "QuantisedScheduler",
    "SchedulerNode",
    "SignalSpec",
    "Status",
    "check_trace_path",
    "counter_is_stale",
    "crc8_sae_j1850",
    "database",
    "decode_episode",
    "decode_index",
    "decode_state",
    "decode_status",
    "default_config",
    "encode_episode",
    "encode_index",
    "encode_state",
    "encode_state_raw",
    "encode_status",
    "frame",
    "frame_crc",
    "has_vcan",
    "interface",
    "interface_names",
    "loopback_only",
    "make_config",
    "message",
    "next_counter",
    "open_bus",
    "open_port",
    "options_without_vcan",
    "partial_path",
    "quantise",
    "register_interface",
    "seal",
    "state_signals",
]
