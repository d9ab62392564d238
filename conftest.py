"""Repository-wide pytest policy: in CI (CSCHED_STRICT_SKIPS=1) a skipped test is a failure,
unless its reason starts with "optional:" (e.g. SocketCAN, which hosted CI kernels lack)."""

from __future__ import annotations

import os

import pytest

STRICT = os.environ.get("CSCHED_STRICT_SKIPS") == "1"
OPTIONAL_PREFIX = "optional:"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):  # noqa: ARG001
    outcome = yield
    report = outcome.get_result()
    if not (STRICT and report.skipped) or hasattr(report, "wasxfail"):
        return
    reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
    reason = reason.removeprefix("Skipped: ")
    if not reason.startswith(OPTIONAL_PREFIX):
        report.outcome = "failed"
        report.longrepr = f"skipped in CI (CSCHED_STRICT_SKIPS=1), which must not: {reason}"
