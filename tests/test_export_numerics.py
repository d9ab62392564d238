"""What the C computes, modelled in numpy: the fused multiply-add against the C library's fmaf,
and the header's logits against the emulation bit for bit (fused and unfused builds); the
kernel variants and the measured table they are chosen from."""

from __future__ import annotations

import ctypes
import ctypes.util
from pathlib import Path

import numpy as np
import pytest

import csched as c
from csched.export import CPolicy, build_shared, write_c_header
from csched.export.kernel_table import best_measured, choose_variant, kernel_table
from csched.export.kernels import Variant, blocked_weights, candidates
from csched.export.numerics import dense32, fma32
from csched.export.states import verification_states
from csched.export.weights import dense_layers, forward

MODELS = Path(__file__).resolve().parents[1] / "models"


def _libm_fmaf():
    libm = ctypes.CDLL(ctypes.util.find_library("m"))
    fn = libm.fmaf
    fn.restype = ctypes.c_float
    fn.argtypes = [ctypes.c_float] * 3
    return fn


def test_fma32_rounds_once_like_the_c_librarys_fmaf():
    rng = np.random.default_rng(3)
    a = rng.standard_normal(4000).astype(np.float32)
    b = rng.standard_normal(4000).astype(np.float32)
    c_ = rng.standard_normal(4000).astype(np.float32)
    # hard cases: the product nearly cancels c, and c far below the product's last bit
    c_[:1000] = -(a[:1000] * b[:1000])
    c_[1000:2000] = (a[1000:2000] * b[1000:2000] * np.float32(2**-26)).astype(np.float32)
    fmaf = _libm_fmaf()
    expected = np.array([fmaf(x, y, z) for x, y, z in zip(a, b, c_, strict=True)], np.float32)
    got = fma32(a, b, c_)
    assert np.array_equal(got.view(np.int32), expected.view(np.int32))
    unfused = (a * b + c_).astype(np.float32)
    assert not np.array_equal(unfused.view(np.int32), expected.view(np.int32))


def test_dense32_sums_in_order():
    w = np.array([[1e8, 1.0, -1e8]], np.float32)
    x = np.array([[1.0, 1.0, 1.0]], np.float32)
    # (0 + 1e8) + 1 rounds the 1 away, then - 1e8: 0; any other order keeps the 1
    assert dense32(x, w, np.zeros(1, np.float32), fused=False)[0, 0] == 0.0


def _has_fma() -> bool:
    try:
        return " fma " in f" {Path('/proc/cpuinfo').read_text().replace(chr(10), ' ')} "
    except OSError:
        return False


@pytest.mark.parametrize("opt", ["-O2", "-O2 -mfma"])
@pytest.mark.parametrize("model", ["dagger.pt", "dagger16.pt"])
def test_host_logits_equal_the_emulation_bit_for_bit(tmp_path, opt, model):
    if "-mfma" in opt and not _has_fma():
        pytest.skip("this CPU has no FMA")
    art = c.load_policy(MODELS / model)
    cp = CPolicy(build_shared(write_c_header(art, tmp_path), opt=opt, out_dir=tmp_path))
    assert cp.fused == ("-mfma" in opt)
    obs = cp.observe_batch(verification_states(2000))
    out = cp.logits_batch(obs)
    emulated = forward(dense_layers(art), obs, art.policy.activation, fused=cp.fused)
    assert np.array_equal(out.view(np.int32), emulated.view(np.int32))


def test_blocked_weights_are_the_kernels_read_order():
    w = np.arange(15, dtype=np.float32).reshape(5, 3)  # 5 outputs, 3 inputs
    flat = blocked_weights(w, 2)
    # block 0 (outputs 0, 1) input-major, block 1, then the rest block (output 4)
    assert flat.tolist() == [0, 3, 1, 4, 2, 5, 6, 9, 7, 10, 8, 11, 12, 13, 14]


def test_variants_fit_the_registers_and_the_table_picks_the_measured_best():
    assert all(v.fits() for v in candidates(64, 64)) and Variant(8, 2) in candidates(64, 64)
    assert not Variant(10, 2).fits()  # 10 + 2 + 20 = 32: s31 is kept for the ReLU's 0.0
    table = kernel_table()
    for (n_in, n_out), rows in table.items():
        v = choose_variant(n_in, n_out)
        assert v == best_measured(rows) and v.fits()
        assert {(r["block"], r["unroll"]) for r in rows} == {
            (x.block, x.unroll) for x in candidates(n_in, n_out)
        }
    picked = next(
        r for r in table[64, 64] if Variant(r["block"], r["unroll"]) == choose_variant(64, 64)
    )
    assert picked["instructions"] == min(r["instructions"] for r in table[64, 64])
    # an unmeasured shape takes the nearest measured one's variant, narrowed to fit
    odd = choose_variant(3, 2)
    assert odd.block <= 2 and odd.unroll <= 3 and odd.fits()
