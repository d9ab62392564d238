"""csched.evaluation: the benchmark of docs/model.md §8 as a library and as `csched-eval`.

Load schedulers (built-ins, policy files, CSNN files), stream them over the benchmark ICs (or a
perturbed scenario) chunk by chunk, summarise, report as a table, JSON, CSV and PNG plots; the
oracle bound. It needs neither stable-baselines3 nor gymnasium, so an evaluation machine never
installs a trainer.

    results = evaluate(load_schedulers(["vf", "heuristic", "models/cem.pt"]), c.benchmark_ics())
    print(format_table(results))

Names load on first use (lazy_loader, from the list in `__init__.pyi`), so a command's
argument check imports no torch, onnxruntime or numba.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
