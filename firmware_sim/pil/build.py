"""Build the reference firmware for QEMU's mps2-an386 (Cortex-M4F) with a policy's header.

The build directory gets the firmware's C sources (package data, `firmware/`), the policy as
`csched_policy.h` (`csched-export --to c`), the frame codec `csched_can.c/h` generated from the
shipped DBC by cantools' C generator, and csched's Cortex-M4F start-up code and linker script
(`csched.export` templates); it is compiled with the flags the export's target check uses.
A build directory reused with the same inputs (policy, sources, DBC, tools) keeps its image.
"""

from __future__ import annotations

import hashlib
import shutil
import sys
from dataclasses import dataclass
from importlib import metadata, resources
from pathlib import Path
from typing import TYPE_CHECKING

from csched.errors import OperationError
from csched.export import DEFAULT_PREFIX, generate_c_header
from csched.export.cortexm import ARM_CC, TARGET_FLAGS, TARGET_OPT
from csched.export.render import render
from csched.export.tools import run_tool
from csched.export.weights import source_sha256
from csched.iofiles import atomic_write_text

if TYPE_CHECKING:  # the policy file's class: torch, which running a bundle needs not
    from csched.artifact import PolicyArtifact

CODEC_NAME = "csched_can"
"""The generated codec's C prefix and file stem (`csched_can.h`, `csched_can.c`)."""
TOOL_TIMEOUT_S = 300.0
"""One build step at most (a loaded machine compiles slowly)."""
WARNINGS = ("-Wall", "-Wextra", "-Werror")


@dataclass(frozen=True)
class Firmware:
    """A built firmware image and what it was built from."""

    elf: Path
    header: Path
    policy_sha256: str

    @property
    def directory(self) -> Path:
        return self.elf.parent


def firmware_sources() -> list[tuple[str, str]]:
    """The reference firmware's C sources and headers, (name, text), as shipped."""
    root = resources.files("csched.firmware_sim.pil").joinpath("firmware")
    files = [f for f in root.iterdir() if f.name.endswith((".c", ".h"))]
    return sorted((f.name, f.read_text()) for f in files)


def _dbc() -> str:
    return resources.files("csched").joinpath("data/csched.dbc").read_text()


def generate_codec(out_dir: Path) -> tuple[Path, Path]:
    """`cantools generate_c_source` on the shipped DBC: the frame codec's .h and .c in `out_dir`."""
    (out_dir / "csched.dbc").write_text(_dbc())
    cmd = [sys.executable, "-m", "cantools", "generate_c_source", "csched.dbc"]
    cmd += ["--database-name", CODEC_NAME, "--output-directory", "."]
    run_tool(cmd, out_dir, "generating the CAN codec with cantools", TOOL_TIMEOUT_S)
    return out_dir / f"{CODEC_NAME}.h", out_dir / f"{CODEC_NAME}.c"


def _build_key(files: dict[str, str], cmd: list[str], work: Path) -> str:
    """A hash of everything the image is made from: sources, DBC and generator, compiler, flags."""
    compiler = (run_tool([ARM_CC, "--version"], work, ARM_CC).splitlines() or ["?"])[0]
    parts = [*(f"{name}\0{text}" for name, text in sorted(files.items())), _dbc()]
    parts += [f"cantools {metadata.version('cantools')}", compiler, " ".join(cmd)]
    return hashlib.sha256("\0\0".join(parts).encode()).hexdigest()


def build_firmware(artifact: PolicyArtifact, out_dir: str | Path) -> Firmware:
    """Write every source into `out_dir` and cross-compile `firmware.elf` there, unless the
    image there was built from exactly these inputs (`firmware.key` holds their hash).

    Raises OperationError when a tool is missing or a step fails.
    """
    work = Path(out_dir)
    work.mkdir(parents=True, exist_ok=True)
    if shutil.which(ARM_CC) is None:
        raise OperationError(
            f"needs {ARM_CC} (apt install gcc-arm-none-eabi libnewlib-arm-none-eabi)"
        )
    files = dict(firmware_sources())
    sources = [name for name in files if name.endswith(".c")] + [f"{CODEC_NAME}.c", "startup.c"]
    files |= {
        f"{DEFAULT_PREFIX}.h": generate_c_header(artifact, DEFAULT_PREFIX),
        "link.ld": render("m4_link.ld.j2"),
        "startup.c": render("m4_startup.c.j2"),
    }
    elf, stamp = work / "firmware.elf", work / "firmware.key"
    cmd = [ARM_CC, *TARGET_FLAGS, TARGET_OPT, *WARNINGS, "-DNODE_TRACE=1", "-T", "link.ld"]
    cmd += ["--specs=rdimon.specs", "-nostartfiles", "-Wl,--gc-sections", *sources]
    cmd += ["-o", elf.name, "-lm"]
    key = _build_key(files, cmd, work)
    built = Firmware(elf, work / f"{DEFAULT_PREFIX}.h", source_sha256(artifact))
    if elf.is_file() and stamp.is_file() and stamp.read_text() == key:
        return built
    stamp.unlink(missing_ok=True)
    for name, text in files.items():
        (work / name).write_text(text)
    generate_codec(work)
    run_tool(cmd, work, "cross-compiling the PIL firmware", TOOL_TIMEOUT_S)
    atomic_write_text(stamp, key)
    return built
