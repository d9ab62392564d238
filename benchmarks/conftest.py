"""Latency bookkeeping for the benchmarks: a `latency` fixture records per-call percentiles, and at
the end of every run a table compares them with the committed `baseline_<area>.json`, so a
slowdown shows in CI output even when it stays inside the gates.

Refresh a baseline (on a quiet machine) with `CSCHED_UPDATE_BASELINE=1 make bench`.

The gates are wall-clock figures: they run under `make bench` (CI's benchmark step), where
pytest-benchmark times them; a run that disables it (xdist, `--benchmark-disable`,
`-p no:benchmark`) skips them rather than gate on untimed calls.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
from pathlib import Path

import pytest

HERE = Path(__file__).parent
UPDATE_ENV = "CSCHED_UPDATE_BASELINE"
SLOWER = 2.0
"""A figure this many times its baseline is flagged in the comparison (not failed: machines differ)."""

_RESULTS: dict[str, dict[str, dict[str, float]]] = {}
"""area -> benchmark name -> {"p50_us", "p99_us"}, filled by the `latency` fixture."""


def _timing_off(config: pytest.Config) -> str | None:
    """Why pytest-benchmark is not timing this run, or None when it is."""
    if not config.pluginmanager.hasplugin("benchmark"):
        return "pytest-benchmark is not loaded"
    if config.getoption("benchmark_disable", False):
        return "--benchmark-disable"
    if getattr(config.option, "numprocesses", None):
        return "xdist workers (pytest-benchmark does not time in parallel)"
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip the benchmarks when nothing times them: their gates would judge untimed calls."""
    why = _timing_off(config)
    if why is None:
        return
    skip = pytest.mark.skip(reason=f"wall-clock benchmarks need timing ({why}): run `make bench`")
    for item in items:
        if item.path.is_relative_to(HERE):
            item.add_marker(skip)


def _area(module_name: str) -> str:
    return module_name.rsplit(".", 1)[-1].removeprefix("test_bench_")


def baseline_path(area: str) -> Path:
    """The committed baseline of one benchmark module (`test_bench_<area>.py`)."""
    return HERE / f"baseline_{area}.json"


class LatencyRecorder:
    """Collects one module's figures for the comparison table."""

    def __init__(self, area: str) -> None:
        self.area = area

    def record(self, name: str, p50_us: float, p99_us: float) -> None:
        """Remember the per-call median and the gated p99 (µs) of benchmark `name`."""
        _RESULTS.setdefault(self.area, {})[name] = {
            "p50_us": round(p50_us, 3),
            "p99_us": round(p99_us, 3),
        }


@pytest.fixture
def latency(request) -> LatencyRecorder:
    """Record latency figures of this module's benchmarks for the baseline comparison."""
    return LatencyRecorder(_area(request.module.__name__))


def _load_baseline(area: str) -> dict[str, dict[str, float]]:
    try:
        return json.loads(baseline_path(area).read_text()).get("results", {})
    except (OSError, ValueError):
        return {}


def _write_baseline(area: str, results: dict[str, dict[str, float]]) -> Path:
    path = baseline_path(area)
    doc = {
        "recorded": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()} {os.cpu_count()} cpu, {platform.python_version()}",
        "load_average_1min": round(os.getloadavg()[0], 2),
        "note": "per call, µs: p50 of every call, p99 of the fastest of 3 calls per state",
        "results": dict(sorted(results.items())),
    }
    path.write_text(json.dumps(doc, indent=2) + "\n")
    return path


def _ratio(now: float, base: float | None) -> str:
    return f"{now / base:5.2f}x" if base else "    - "


def pytest_terminal_summary(terminalreporter) -> None:
    """Print every recorded figure next to its baseline (and rewrite baselines when asked)."""
    if not _RESULTS:
        return
    tr = terminalreporter
    tr.section("latency vs committed baseline (per call, µs; p99 = fastest of 3 per state)")
    tr.write_line(
        f"{'benchmark':<34}{'p50':>9}{'base':>9}{'ratio':>8}{'p99':>10}{'base':>9}{'ratio':>8}"
    )
    for area, results in sorted(_RESULTS.items()):
        base = _load_baseline(area)
        for name, now in sorted(results.items()):
            b = base.get(name, {})
            b50, b99 = b.get("p50_us"), b.get("p99_us")
            slow = any(
                ref and val / ref > SLOWER
                for val, ref in ((now["p50_us"], b50), (now["p99_us"], b99))
            )
            tr.write_line(
                f"{area + ':' + name:<34}{now['p50_us']:>9.2f}{b50 or float('nan'):>9.2f}"
                f"{_ratio(now['p50_us'], b50):>8}{now['p99_us']:>10.2f}"
                f"{b99 or float('nan'):>9.2f}{_ratio(now['p99_us'], b99):>8}"
                + (f"  <- over {SLOWER:g}x baseline" if slow else "")
                + ("" if b else "  (no baseline)")
            )
        if os.environ.get(UPDATE_ENV) == "1":
            written = _write_baseline(area, base | results)
            tr.write_line(f"baseline written: {written}")
