"""The tests that need SocketCAN's vcan0: they run where it exists (scripts/setup-vcan.sh) and,
on a host without it, inside the Linux guest of tests/test_vcan_guest.py (`-m needs_vcan`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import pytest

from csched.runtime.can import has_vcan

F = TypeVar("F", bound=Callable[..., object])
NO_VCAN = (
    "optional: no SocketCAN vcan0 on this host (scripts/setup-vcan.sh creates it; "
    "tests/test_vcan_guest.py runs this test in a Linux guest with vcan0)"
)


def needs_vcan(test: F) -> F:
    """Mark `test` as needing vcan0 and skip it (optional: the guest runs it) where it is absent."""
    return pytest.mark.needs_vcan(pytest.mark.skipif(not has_vcan(), reason=NO_VCAN)(test))
