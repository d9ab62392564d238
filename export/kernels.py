"""The float dense kernel of the header: outputs in blocks whose running sums stay in registers,
weights stored in the order the kernel reads them (each read once, front to back), one fused
multiply-add per weight, and a hidden layer's ReLU applied to the sums before they are stored.

Every variant computes the same thing bit for bit: for each output o, acc = b[o], then
acc = fma(w[o][i], x[i], acc) for i = 0, 1, ... in order (or acc + w x, unfused, where the host
has no FMA). A variant (`block` outputs in registers, `unroll` inputs per pass) changes only the
speed, so the per-layer choice (`kernel_table`) is free to follow the measurement. On an
ARMv7E-M / ARMv8-M core with a single-precision FPU the header uses inline assembly: one VLDM
for `unroll` inputs, one VLDM for `block` x `unroll` weights, then that many VFMA.

>>> blocked_weights(np.arange(6, dtype=np.float32).reshape(3, 2), 2).tolist()
[0.0, 2.0, 1.0, 3.0, 4.0, 5.0]
>>> Variant(8, 2).fits()
True
>>> Variant(10, 2).fits()   # 10 sums, 2 inputs, 20 weights: s31 is kept for 0.0
False
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FP_REGISTERS = 31
"""Single-precision registers s0..s30 of the FPv4/FPv5 register file a pass may use; s31 holds
0.0 for a fused ReLU."""
ZERO = f"s{FP_REGISTERS}"


@dataclass(frozen=True, order=True)
class Variant:
    """`block` output sums held in registers, `unroll` inputs (and block x unroll weights) per
    pass of the inner loop."""

    block: int
    unroll: int

    def fits(self) -> bool:
        """Sums, inputs and weights of one pass fit the FPU's registers."""
        b, u = self.block, self.unroll
        return b >= 1 and u >= 1 and b + u + b * u <= FP_REGISTERS

    @property
    def name(self) -> str:
        return f"b{self.block}u{self.unroll}"


def candidates(n_in: int, n_out: int) -> list[Variant]:
    """Every variant that fits the registers for a layer of this shape (no block wider than the
    layer, no unroll beyond its inputs)."""
    return [
        v
        for b in range(1, min(n_out, FP_REGISTERS) + 1)
        for u in range(1, min(n_in, FP_REGISTERS) + 1)
        if (v := Variant(b, u)).fits()
    ]


def blocked_weights(weight: np.ndarray, block: int) -> np.ndarray:
    """`weight` (out, in) in the kernel's read order: per block of outputs, input-major."""
    w = np.asarray(weight, np.float32)
    parts = [w[o : o + block].T.ravel() for o in range(0, w.shape[0], block)]
    return np.concatenate(parts)


def _regs(first: int, count: int) -> str:
    return f"{{s{first}}}" if count == 1 else f"{{s{first}-s{first + count - 1}}}"


def _pass(nb: int, u: int) -> list[str]:
    """One pass: u inputs, nb x u weights, nb x u VFMA (sums in s0.., inputs after them)."""
    x0, w0 = nb, nb + u
    lines = [f"vldmia %[xp]!, {_regs(x0, u)}", f"vldmia %[w]!, {_regs(w0, nb * u)}"]
    for k in range(u):
        lines += [f"vfma.f32 s{j}, s{w0 + k * nb + j}, s{x0 + k}" for j in range(nb)]
    return lines


def _relu(nb: int) -> list[str]:
    """sum = sum > 0 ? sum : 0 for each of the nb sums (NaN and -0 give +0, as the C does)."""
    lines = []
    for j in range(nb):
        lines += [
            f"vcmpe.f32 s{j}, #0",
            "vmrs APSR_nzcv, fpscr",
            "it le",
            f"vmovle.f32 s{j}, {ZERO}",
        ]
    return lines


def _blocks(nb: int, count: int, n_in: int, unroll: int, label: int, relu: bool) -> list[str]:
    """`count` blocks of nb outputs: bias into the sums, the passes over the inputs, (ReLU,)
    store."""
    u = min(unroll, n_in)
    passes, tail = divmod(n_in, u)
    body = [f"vldmia %[b]!, {_regs(0, nb)}", "mov %[xp], %[x]"]
    if passes > 1:
        body += [f"mov %[n], #{passes}", f"{label + 1}:", *_pass(nb, u)]
        body += ["subs %[n], %[n], #1", f"bne {label + 1}b"]
    else:
        body += _pass(nb, u)
    if tail:
        body += _pass(nb, tail)
    if relu:
        body += _relu(nb)
    body.append(f"vstmia %[o]!, {_regs(0, nb)}")
    if count == 1:
        return body
    return [f"mov %[nb], #{count}", f"{label}:", *body, "subs %[nb], %[nb], #1", f"bne {label}b"]


def asm_dense(n_in: int, n_out: int, variant: Variant, relu: bool = False) -> list[str]:
    """The instructions of one layer (operands %[w], %[b], %[x], %[o] and scratch %[xp], %[n],
    %[nb]); full blocks first, then one block of the remaining outputs; `relu` applies the
    activation to the sums before they are stored."""
    full, rest = divmod(n_out, variant.block)
    lines = ["mov %[n], #0", f"vmov {ZERO}, %[n]"] if relu else []
    if full:
        lines += _blocks(variant.block, full, n_in, variant.unroll, 1, relu)
    if rest:
        lines += _blocks(rest, 1, n_in, variant.unroll, 3, relu)
    return lines


def clobbers(variant: Variant, relu: bool = False) -> str:
    """The asm clobber list: every FP register the variant touches, the flags and memory."""
    used = variant.block + variant.unroll + variant.block * variant.unroll
    regs = [*(f"s{r}" for r in range(used)), *([ZERO] if relu else [])]
    return ", ".join([*(f'"{r}"' for r in regs), '"cc"', '"memory"'])


@dataclass(frozen=True)
class Kernel:
    """One layer's kernel as the templates place it (templates/dense_asm.j2)."""

    variant: Variant
    asm: list[str]
    clobbers: str
    relu: bool

    @classmethod
    def of(cls, n_in: int, n_out: int, variant: Variant, relu: bool = False) -> Kernel:
        asm = asm_dense(n_in, n_out, variant, relu)
        return cls(variant, asm, clobbers(variant, relu), relu)
