"""The CAN stack's bus layer: interfaces by name, CanPort, and a serial-line (slcan) bus that
plugs in by name alone: a whole SIL run over slcan between two processes, through a loopback
TCP hub standing in for the serial line."""

from __future__ import annotations

import selectors
import socket
import threading
from collections.abc import Iterator

import numpy as np
import pytest
from vcan import needs_vcan

import csched as c
from csched.firmware_sim import FirmwareConfig, SilOptions, run_sil
from csched.runtime.can import (
    INDEX_ID,
    STATE_ID,
    BusConfig,
    Interface,
    SchedulerNode,
    decode_index,
    encode_state,
    interface_names,
    make_config,
    open_port,
    register_interface,
)


class SerialHub:
    """A loopback TCP server that copies every byte a client sends to every other client: the
    shared medium of a CAN bus, for slcan endpoints that talk `socket://127.0.0.1:PORT`."""

    def __init__(self) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.clients: list[socket.socket] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.server, selectors.EVENT_READ)
        self.server.setblocking(False)
        while not self.stop.is_set():
            for key, _ in sel.select(timeout=0.05):
                # every connection already made joins before any byte is copied: a client that
                # connected before another sent must not miss what it sent
                self._accept_pending(sel)
                if key.fileobj is self.server:
                    continue
                src = key.fileobj
                assert isinstance(src, socket.socket)
                data = src.recv(65536)
                if not data:
                    sel.unregister(src)
                    self.clients.remove(src)
                    continue
                for dst in self.clients:
                    if dst is not src:
                        dst.sendall(data)
        sel.close()

    def _accept_pending(self, sel: selectors.BaseSelector) -> None:
        while True:
            try:
                client, _ = self.server.accept()
            except BlockingIOError:
                return
            client.setblocking(True)
            self.clients.append(client)
            sel.register(client, selectors.EVENT_READ)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2)
        for client in self.clients:
            client.close()
        self.server.close()


@pytest.fixture
def hub() -> Iterator[SerialHub]:
    h = SerialHub()
    yield h
    h.close()


class Lqr:
    name = "lqr"

    def select(self, state) -> int:
        return c.LQR

    def reset(self) -> None:
        pass


def test_a_port_over_slcan_carries_state_and_index(hub):
    exchange_state_and_index(make_config("slcan", f"socket://127.0.0.1:{hub.port}"))


@needs_vcan
def test_a_port_over_socketcan_carries_state_and_index():
    exchange_state_and_index(make_config("socketcan"))


def exchange_state_and_index(cfg: BusConfig) -> None:
    """One STATE from a plant port answered by a scheduler node on another port of `cfg`."""
    plant, sched = open_port(cfg, (INDEX_ID,)), open_port(cfg, (STATE_ID,))
    try:
        node = SchedulerNode(sched, Lqr())
        assert plant.send(STATE_ID, encode_state(7, np.array([0.1, 0.0, 0.2, 0.0])))
        msg = sched.recv(5.0)
        assert msg is not None and msg.arbitration_id == STATE_ID
        node.handle(msg)
        answer = plant.recv(5.0)
        assert answer is not None
        frame = decode_index(bytes(answer.data))
        assert (frame.counter, frame.index) == (7, c.LQR)
    finally:
        plant.shutdown()
        sched.shutdown()


def test_a_sil_run_over_slcan_between_two_processes(policy_file, hub):
    bus = make_config("slcan", f"socket://127.0.0.1:{hub.port}")
    opts = SilOptions(bus, firmware=FirmwareConfig(steps=30))
    report = run_sil(policy_file, c.benchmark_ics(2), opts)
    d = report.to_dict()
    assert report.error is None, report.error
    assert d["interface"] == "slcan" and d["frames"]["lost"] == 0
    assert d["frames"]["sent"] == d["scheduler"]["answered"] == d["frames"]["received"]
    assert d["agreement_with_sim"]["unexplained"] == 0 and report.scheduler_exit == 0


def test_interfaces_are_found_by_name_and_new_ones_plug_in(monkeypatch):
    from csched.runtime.can import bus as bus_layer

    monkeypatch.setattr(bus_layer, "_INTERFACES", dict(bus_layer._INTERFACES))
    assert {"socketcan", "udp_multicast", "virtual", "slcan"} <= set(interface_names())
    with pytest.raises(c.ConfigError, match="unknown CAN interface 'tpu'"):
        make_config("tpu")
    register_interface(Interface("test-virtual", "default", {}, cross_process=False))
    cfg = make_config("test-virtual")
    assert cfg.channel == "default" and not cfg.cross_process
    with pytest.raises(c.ConfigError, match="needs a channel"):
        make_config("slcan")
    with pytest.raises(c.ConfigError, match="loopback"):
        make_config("slcan", "socket://192.0.2.1:5000").check()
    make_config("slcan", "/dev/ttyACM0").check()  # a serial adapter's device path is fine
