"""Measure the dense-kernel variants of a layer shape on the Cortex-M4F under QEMU: instructions
per call (SysTick under `-icount shift=0`, calibrated) and bytes of code, at the export's flags.
`scripts/measure_kernels.py` runs it over a grid of shapes and writes `kernel_table.json`."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

from .cortexm import ARM_CC, TARGET_OPT, build_and_boot, instructions_per_tick
from .kernels import Kernel, Variant, candidates
from .render import render
from .tools import run_tool

REPS = 10
CALIBRATION = 100_000
ARM_NM = "arm-none-eabi-nm"
GRID_IN = (5, 8, 16, 32, 64, 128)
GRID_OUT = (1, 3, 8, 16, 32, 64, 128)
"""The shapes `scripts/measure_kernels.py` measures (inputs x outputs)."""


def measure_shape(
    n_in: int, n_out: int, variants: list[Variant] | None = None, opt: str = TARGET_OPT
) -> list[dict[str, int]]:
    """[{"block", "unroll", "instructions", "text"}] for each variant (default: all that fit)."""
    kernels = [Kernel.of(n_in, n_out, v) for v in variants or candidates(n_in, n_out)]
    source = render(
        "m4_kernels.c.j2", n_in=n_in, n_out=n_out, kernels=kernels, reps=REPS, cal=CALIBRATION
    )
    with tempfile.TemporaryDirectory(prefix="csched-m4-kernels-") as tmp:
        work = Path(tmp)
        (work / "kernels.c").write_text(source)
        out = build_and_boot(work, ["kernels.c"], opt, f"the {n_in}x{n_out} kernels", 300)
        symbols = run_tool([ARM_NM, "--print-size", "prog.elf"], work, ARM_NM)
    sizes = {}
    for line in symbols.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[3].startswith("kernel_"):
            sizes[parts[3].removeprefix("kernel_")] = int(parts[1], 16)
    lines = [line.split() for line in out.splitlines()]
    cal = next(row for row in lines if row[:1] == ["C"])
    per_tick = instructions_per_tick(int(cal[1]), int(cal[2]))
    ticks = {row[1]: int(row[2]) for row in lines if row[:1] == ["K"]}
    return [
        {
            "block": k.variant.block,
            "unroll": k.variant.unroll,
            "instructions": round(ticks[k.variant.name] * per_tick / REPS),
            "text": sizes[k.variant.name],
        }
        for k in kernels
    ]


def measure_table(path: Path, opt: str = TARGET_OPT) -> dict[str, object]:
    """Measure every shape of the grid and write the table to `path` (JSON)."""
    shapes = [
        {"n_in": n_in, "n_out": n_out, "variants": measure_shape(n_in, n_out, opt=opt)}
        for n_in in GRID_IN
        for n_out in GRID_OUT
    ]
    table: dict[str, object] = {
        "target": f"Cortex-M4F, QEMU mps2-an386, {ARM_CC} {opt}",
        "shapes": shapes,
    }
    path.write_text(json.dumps(table, indent=1) + "\n")
    return table
