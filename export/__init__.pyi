"""Static interface of csched.export (export/__init__.py loads these names lazily)."""

from .cache import CompileCache, default_cache_dir
from .cbuild import build_shared
from .cgen import check_prefix
from .cheader import (
    DEFAULT_PREFIX,
    HEADER_FORMAT_VERSION,
    NO_INDEX,
    generate_c_header,
    write_c_header,
)
from .cortexm import TargetRun, TargetSize, run_on_target, target_size
from .cpolicy import CPolicy, CScheduler
from .model import ExportModel, NumpyScheduler, as_model
from .onnx_export import OPSET, build_onnx, export_onnx
from .pipeline import ExportResult, export_policy
from .reports import VerifySummary
from .verify import verify
from .weights import dense_layers, quantise

__all__ = [
    "DEFAULT_PREFIX",
    "HEADER_FORMAT_VERSION",
    "NO_INDEX",
    "OPSET",
    "CPolicy",
    "CScheduler",
    "CompileCache",
    "ExportModel",
    "ExportResult",
    "NumpyScheduler",
    "TargetRun",
    "TargetSize",
    "VerifySummary",
    "as_model",
    "build_onnx",
    "build_shared",
    "check_prefix",
    "default_cache_dir",
    "dense_layers",
    "export_onnx",
    "export_policy",
    "generate_c_header",
    "quantise",
    "run_on_target",
    "target_size",
    "verify",
    "write_c_header",
]
