"""csched runtime: the fixed-step 10 ms loop with deadline measurement and enforcement, its
statistics, the policy backends (torch, onnxruntime, C) behind one `select(state) -> index`,
the one plant loop and deadline accounting the SIL shares, and the CAN stack (`.can`). A
backend applies the policy's held selection and remembers its last answer; reset it per run.

    loop = FixedStepLoop(period_s=0.01, fallback="hold", max_misses=3)
    backend = make_backend("c", "models/cem.pt")
    result = loop.run(
        lambda k: backend.select(read_state()), send_index, duration_s=60, reset=backend.reset
    )
    print(result.stats(backend.name).table())

Names load on first use (lazy_loader, from the list in `__init__.pyi`), so a command's
argument check imports no torch, onnxruntime or numba.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
