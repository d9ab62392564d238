"""Measure every dense-kernel variant on the Cortex-M4F (QEMU) for a grid of layer shapes and
write the table the export picks each layer's variant from (export/kernel_table.json).

Usage: python scripts/measure_kernels.py [OUT.json]   (needs arm-none-eabi-gcc, qemu-system-arm)
"""

from __future__ import annotations

import sys
from pathlib import Path

from csched.export.kernel_bench import measure_table
from csched.export.kernel_table import TABLE_PATH, best_measured


def main() -> None:
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else TABLE_PATH
    table = measure_table(path)
    for shape in table["shapes"]:  # type: ignore[attr-defined]
        best = best_measured(shape["variants"])
        print(f"{shape['n_in']:4d} -> {shape['n_out']:4d}: {best.name}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
