"""The Ray head address of `--address` / RAY_ADDRESS, checked in a few seconds without importing
Ray (or torch): HOST:PORT, and a head that accepts a TCP connection. `ray.init` alone would
retry a dead address for minutes; every command that takes one checks it first."""

from __future__ import annotations

import os
import socket

from .errors import ConfigError

LOOPBACK = "127.0.0.1"
LOCAL_NAMES = (LOOPBACK, "localhost", "::1")
REACH_TIMEOUT_S = 5.0
"""How long a --address may take to accept a connection before it is refused."""


def host_port(address: str) -> tuple[str, int] | None:
    """('10.0.0.1', 6379) from 'HOST:PORT' or 'ray://HOST:PORT'; None for anything else."""
    host, sep, port = address.split("://", 1)[-1].rpartition(":")
    return (host.strip("[]"), int(port)) if sep and host and port.isdigit() else None


def check_address(given: str | None = None) -> str:
    """Refuse, in a few seconds and before any work, a Ray address (`given`, else RAY_ADDRESS)
    that is not HOST:PORT or where no Ray head answers (`ray.init` would retry for minutes);
    'auto' (the head started on this machine) is left to Ray. Returns how the address was
    given, for messages ('' when there is none: a local instance)."""
    address = given or os.environ.get("RAY_ADDRESS") or None
    if address is None:
        return ""
    where = f"--address {address}" if given else f"RAY_ADDRESS={address}"
    _check_reachable(where, address, host_port(address))
    return where


def _check_reachable(where: str, address: str, target: tuple[str, int] | None) -> None:
    """Raise ConfigError unless a Ray head accepts a connection at `target` within
    REACH_TIMEOUT_S ('auto' is left to Ray)."""
    if address == "auto":
        return
    if target is None:
        raise ConfigError(f"{where}: give the Ray head as HOST:PORT, e.g. 10.0.0.1:6379")
    try:
        with socket.create_connection(target, timeout=REACH_TIMEOUT_S):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigError(
            f"{where}: no Ray head answers there ({reason}); start one with `ray start --head` "
            "or check the address"
        ) from None
