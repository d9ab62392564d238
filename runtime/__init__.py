"""csched runtime: the fixed-step 10 ms loop with deadline measurement and enforcement, its
statistics, and the policy backends (torch, onnxruntime, C) behind one `select(state) -> index`.

    loop = FixedStepLoop(period_s=0.01, fallback="hold", max_misses=3)
    backend = make_backend("c", "models/cem.pt")
    result = loop.run(lambda k: backend.select(read_state()), apply=send_index, duration_s=60)
    print(result.stats(backend.name).table())
"""

from .backends import (
    Backend,
    TorchBackend,
    as_artifact,
    backend_names,
    make_backend,
    register_backend,
)
from .clock import NS_PER_S, Clock, FakeClock, MonotonicClock, wait_until
from .closed_loop import ClosedLoopResult, PlantSim, inject_delay, injected_ticks, run_closed_loop
from .loop import HOLD, FixedStepLoop, LoopResult, TickRecord, resolve_fallback
from .realtime import RealtimeOptions, realtime_session
from .stats import HISTOGRAM_EDGES_US, DeadlineStats, histogram_us, percentiles_us

__all__ = [
    "HISTOGRAM_EDGES_US",
    "HOLD",
    "NS_PER_S",
    "Backend",
    "Clock",
    "ClosedLoopResult",
    "DeadlineStats",
    "FakeClock",
    "FixedStepLoop",
    "LoopResult",
    "MonotonicClock",
    "PlantSim",
    "RealtimeOptions",
    "TickRecord",
    "TorchBackend",
    "as_artifact",
    "backend_names",
    "histogram_us",
    "inject_delay",
    "injected_ticks",
    "make_backend",
    "percentiles_us",
    "realtime_session",
    "register_backend",
    "resolve_fallback",
    "run_closed_loop",
    "wait_until",
]
