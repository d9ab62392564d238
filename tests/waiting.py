"""Waiting in process tests: poll a condition up to a deadline, fail the test with what it awaited."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

import pytest

T = TypeVar("T")


def wait_for(
    predicate: Callable[[], T | None], timeout_s: float, what: str, poll_s: float = 0.1
) -> T:
    """The first truthy value of `predicate()` within `timeout_s`; else the test fails."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(poll_s)
    pytest.fail(f"timed out after {timeout_s:.0f} s waiting for {what}")
