"""The whole export as one call: stage files beside the output, verify them, then move them in.

Nothing lands in the output directory unless every file was generated (and, by default,
verified): a failed or interrupted export (an error, Ctrl-C, or SIGTERM through csched-export)
leaves the directory as it was; the staging directory is removed on the way out. `bundle` and
`all` write the same files (header, host library, both ONNX, `manifest.json`, see
`csched.bundle`): `bundle` makes `-o DIR` the bundle by renaming the staged directory into place,
`all` moves the files into an existing directory, the manifest last.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

from csched.artifact import PolicyArtifact
from csched.errors import ConfigError
from csched.progress import progress_bar
from csched.shutdown import deferred_signals

from .bundle import check_bundle_target, install_bundle, manifest, write_manifest
from .cbuild import build_shared
from .cgen import FORMATS, check_prefix
from .cheader import DEFAULT_PREFIX, write_c_header
from .cortexm import missing_tools, target_size
from .cpolicy import CPolicy
from .model import ExportModel
from .onnx_export import export_onnx
from .reports import VerifySummary
from .states import N_STATES
from .verify import verify

STAGE_PREFIX = ".csched-export-"
"""The staging directory inside the output directory (removed however the export ends)."""


@dataclass
class ExportResult:
    """Files written (empty when verification failed) and the verification summary, if run."""

    files: list[Path] = field(default_factory=list)
    summary: VerifySummary | None = None

    @property
    def passed(self) -> bool:
        return self.summary is None or self.summary.passed


def _writable_dir(out_dir: Path) -> None:
    """Create `out_dir` if needed and prove it takes a file; ConfigError otherwise."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out_dir):
            pass
    except OSError as exc:
        raise ConfigError(
            f"cannot write to output directory {out_dir}: {exc.strerror or exc}; "
            "pass a writable -o DIR"
        ) from exc


def export_policy(
    artifact: PolicyArtifact,
    out_dir: str | Path,
    to: str = "all",
    prefix: str = DEFAULT_PREFIX,
    int8: bool = False,
    run_verify: bool = True,
    n_states: int = N_STATES,
    target: bool = True,
    cache: bool = True,
) -> ExportResult:
    """Export `artifact` as `to` ("c", "onnx", "bundle" or "all") into `out_dir`; verify unless
    told not to.

    Files: `<prefix>.h` (int8 weights with `int8`), `<prefix>.onnx` (input obs) and
    `<prefix>_state.onnx` (input state); a bundle adds `lib<prefix>.so` (the header built for
    this host) and `manifest.json`. `target` adds the Cortex-M4F run when its tools exist.
    `cache=False` compiles the host libraries in a private temporary directory, removed after.
    """
    if to not in FORMATS:
        raise ConfigError(f"--to must be one of {', '.join(FORMATS)}, got {to!r}")
    if int8 and to == "onnx":
        raise ConfigError("--int8 quantises the C header; use --to c or --to all")
    p = check_prefix(prefix)
    out = Path(out_dir)
    whole = to == "bundle"  # the bundle is the directory, renamed in; else files move into it
    if whole:
        check_bundle_target(out)
    _writable_dir(out.parent if whole else out)
    want_bundle = to in ("bundle", "all")
    want_c, want_onnx = want_bundle or to == "c", want_bundle or to == "onnx"
    stages = 1 + want_onnx + (3 if run_verify else 0) + want_bundle
    with ExitStack() as stack:
        bar = stack.enter_context(progress_bar(stages, "export", "stage", leave=False))
        with deferred_signals():  # each directory is the stack's to remove before a signal lands
            stage = Path(
                stack.enter_context(
                    tempfile.TemporaryDirectory(
                        prefix=STAGE_PREFIX,
                        dir=out.parent if whole else out,
                        ignore_cleanup_errors=whole,  # renamed into place when complete
                    )
                )
            )
            build_dir = None
            if not cache:
                build_dir = stack.enter_context(tempfile.TemporaryDirectory(prefix="csched-build-"))
        shipped: list[Path] = []
        bar.set_description("C header")
        model = ExportModel(artifact)  # every writer below takes it: one calibration per export
        float_header = write_c_header(model, stage / "float" if int8 else stage, p)
        header = write_c_header(model, stage, p, int8=int8) if int8 else None
        if want_c:
            shipped.append(header or float_header)
        bar.update()
        onnx_paths = []
        if want_onnx:
            bar.set_description("ONNX")
            onnx_paths = [
                export_onnx(model, stage / f"{p}.onnx"),
                export_onnx(model, stage / f"{p}_state.onnx", raw_state=True),
            ]
            shipped += onnx_paths
            bar.update()
        summary = None
        if run_verify:
            bar.set_description("compile C")
            c_float = CPolicy(build_shared(float_header, p, build_dir), p) if want_c else None
            c_int8 = CPolicy(build_shared(header, p, build_dir), p) if header else None
            bar.update()
            bar.set_description("parity + Cortex-M4F" if target else "parity")
            tools = missing_tools()
            run_target = target and want_c and not tools
            summary = verify(
                model,
                c_float,
                onnx_paths,
                n_states,
                int8_c_policy=c_int8,
                target_header=(header or float_header) if run_target else None,
                target_prefix=p,
            )
            if run_target and header is not None and summary.int8 is not None:
                summary.int8.flash_bytes = {
                    "float": target_size(float_header, p).flash,
                    "int8": target_size(header, p).flash,
                }
            if target and want_c and tools:
                summary.notes.append(
                    f"Cortex-M4F run skipped: needs {', '.join(tools)} "
                    "(apt install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)"
                )
            bar.update(2)
        if summary is not None and not summary.passed:
            return ExportResult([], summary)
        if want_bundle:
            bar.set_description("bundle")
            shipped_header = header or float_header
            library = stage / f"lib{p}.so"
            shutil.copyfile(build_shared(shipped_header, p, build_dir), library)
            roles = dict(zip(("header", "onnx", "onnx_state"), shipped, strict=True))
            roles["library"] = library
            shipped += [library, write_manifest(stage, manifest(model, roles, p, int8, summary))]
            bar.update()
        if whole:
            shutil.rmtree(stage / "float", ignore_errors=True)
            install_bundle(stage, out)
            return ExportResult([out / path.name for path in shipped], summary)
        files = []
        for path in shipped:
            final = out / path.name
            os.replace(path, final)
            files.append(final)
    return ExportResult(files, summary)
