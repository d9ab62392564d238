"""csched.export: a trained scheduler as a header-only C99 file and as ONNX, proven equal to Python.

Stable API (other packages build on it; signatures do not change):

- `generate_c_header(artifact, prefix="csched_policy", int8=False, created=None) -> str`
- `write_c_header(artifact, out_dir, prefix="csched_policy", int8=False) -> Path`  (`<prefix>.h`)
- `build_shared(header_path, prefix="csched_policy", out_dir=None, cc="gcc", opt="-O2") -> Path`
  (host `.so` of the header plus a ctypes shim, cached by content hash)
- `CPolicy(lib_path, prefix="csched_policy")`: `select(state4) -> int`,
  `select_batch((N, 4)) -> (N,) int64`, `logits_batch((N, 5)) -> (N, n_out)`,
  `force(index, state4) -> float`, `step(state4) -> (index, force)`, plus `observe_batch`,
  `force_batch`, `step_batch`, `policy_force_batch` (force policies), `bench_ns`
- `export_onnx(artifact, path, raw_state=False, int8=False) -> Path`
  (input `obs` [N, 5] or `state` [N, 4]; outputs `logits` + `index` int64, or `force` [N, 1])
"""

from .cbuild import CPolicy, build_shared
from .cgen import check_prefix
from .cheader import DEFAULT_PREFIX, HEADER_FORMAT_VERSION, generate_c_header, write_c_header
from .onnx_export import OPSET, build_onnx, export_onnx
from .weights import NumpyScheduler, dense_layers, quantise

__all__ = [
    "DEFAULT_PREFIX",
    "HEADER_FORMAT_VERSION",
    "OPSET",
    "CPolicy",
    "NumpyScheduler",
    "build_onnx",
    "build_shared",
    "check_prefix",
    "dense_layers",
    "export_onnx",
    "generate_c_header",
    "quantise",
    "write_c_header",
]
