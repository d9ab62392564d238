"""csched firmware_sim: software-in-the-loop over CAN. The plant node (the 1 kHz plant on the
runtime's plant loop, and its 100 Hz firmware with hold / safe fallback and frame checks), fault
injection, the loopback-only network namespace, and the `csched-sil` harness that runs both
nodes, compares every episode with `c.rollout`, and cleans up after itself (and after a
killed run).

    report = run_sil("models/cem.pt", c.benchmark_ics()[:50],
                     SilOptions(make_config("udp_multicast"), netns=True))
    print(report.to_dict()["agreement_with_sim"])

Names load on first use (lazy_loader, from the list in `__init__.pyi`), so a command's
argument check imports no torch, onnxruntime or numba.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
