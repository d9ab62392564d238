"""Held selection in the export: the header's margin, `_select_held`/`_step_held` against
`csched.held_choice` (host, int8, Cortex-M4F), the parity report, and the ONNX metadata."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

import csched as c
from csched.export import (
    CPolicy,
    CScheduler,
    NumpyScheduler,
    build_shared,
    export_onnx,
    write_c_header,
)
from csched.export.cortexm import missing_tools, target_size
from csched.export.nonfinite import host_held_rows, nonfinite_states, violations
from csched.export.onnx_export import onnx_metadata
from csched.export.reference import HELD_PREVIOUS, Reference
from csched.export.states import verification_states
from csched.export.verify import target_check, verify

ROOT = Path(__file__).resolve().parents[1]
MARGIN = 0.25


@pytest.fixture(scope="module")
def held(tmp_path_factory):
    """models/dagger.pt's network with a margin of 0.25 and without one, headers and libraries."""
    out = tmp_path_factory.mktemp("export_held")
    shipped = c.load_policy(ROOT / "models" / "dagger.pt")
    art = dataclasses.replace(shipped, hysteresis=MARGIN)
    plain = dataclasses.replace(shipped, hysteresis=0.0)
    headers = {
        "held": write_c_header(art, out, "hpol"),
        "plain": write_c_header(plain, out, "ppol"),
        "int8": write_c_header(art, out, "qpol", int8=True),
    }
    libs = {k: CPolicy(build_shared(h, h.stem), h.stem) for k, h in headers.items()}
    return art, plain, headers, libs


def _logits(art, states):
    with torch.no_grad():
        return art.policy(torch.from_numpy(c.observe(states))).numpy()


def test_the_margin_is_a_macro_that_reads_back_exactly(held, tmp_path):
    art, plain, headers, libs = held
    assert "#define HPOL_HYSTERESIS 0.25f" in headers["held"].read_text()
    assert "#define PPOL_HYSTERESIS 0.0f" in headers["plain"].read_text()
    assert libs["held"].hysteresis == MARGIN and libs["plain"].hysteresis == 0.0
    odd = write_c_header(dataclasses.replace(art, hysteresis=0.1), tmp_path, "odd").read_text()
    assert "#define ODD_HYSTERESIS 0.1f" in odd  # parses to float32(0.1), held_choice's margin


def test_held_selection_keeps_below_the_margin_and_switches_above_it(held):
    """States whose gap between the best logit and another controller's straddles the margin."""
    art, _, _, libs = held
    cp = libs["held"]
    states = verification_states(10_000)
    z = _logits(art, states)
    best = z.argmax(axis=1)
    below, above = 0, 0
    for other in range(3):
        gap = z[np.arange(len(z)), best] - z[:, other]
        keep = (other != best) & (gap > 0.02) & (gap < MARGIN - 0.02)
        switch = (other != best) & (gap > MARGIN + 0.02) & (gap < 3 * MARGIN)
        below, above = below + int(keep.sum()), above + int(switch.sum())
        held_keep = cp.select_held_batch(states[keep], other)
        held_switch = cp.select_held_batch(states[switch], other)
        assert (held_keep == other).all()  # the running controller stays
        assert (held_switch == best[switch]).all()  # a clear winner takes over
        assert (cp.select_batch(states[keep]) == best[keep]).all()  # _select still the argmax
        for s in states[keep][:5]:
            assert cp.select_held(s, other) == other
            index, u = cp.step_held(s, other)
            assert index == other and u == pytest.approx(cp.force(other, s), abs=0.0)
    assert below > 20 and above > 20, (below, above)


def test_previous_outside_the_controllers_gives_the_argmax(held):
    _, _, _, libs = held
    cp = libs["held"]
    states = verification_states(2000)
    argmax = cp.select_batch(states)
    for previous in (-1, 3, -7, 100, 2**40, -(2**40)):
        np.testing.assert_array_equal(cp.select_held_batch(states, previous), argmax)
        assert cp.select_held(states[0], previous) == argmax[0]
    per_row = np.resize(np.array([-1, 3, 2**33]), len(states))
    np.testing.assert_array_equal(cp.select_held_batch(states, per_row), argmax)


def test_margin_zero_held_is_exactly_the_plain_step(held):
    _, _, _, libs = held
    cp = libs["plain"]
    states = verification_states(10_000)
    index, force = cp.step_batch(states)
    for previous in HELD_PREVIOUS:
        np.testing.assert_array_equal(cp.select_held_batch(states, previous), index)
        h_index, h_force = cp.step_held_batch(states, previous)
        np.testing.assert_array_equal(h_index, index)
        assert h_force.tobytes() == force.tobytes()  # bit for bit


def test_held_rows_of_nonfinite_states(held):
    _, _, _, libs = held
    rows = host_held_rows(libs["held"], nonfinite_states())
    assert rows.shape == (12, 3 * len(HELD_PREVIOUS))
    assert (rows[:, 2::3] == 0.0).all() and not np.signbit(rows[:, 2::3]).any()
    assert (np.delete(rows, np.s_[2::3], axis=1) == -1).all()
    plain = np.zeros((12, 9))
    plain[:, [0, 2]] = -1
    assert violations(plain, rows) == 0
    broken = rows.copy()
    broken[4, 3] = 1  # select_held answered SM for a NaN state
    assert violations(plain, broken) == 1


def test_verify_reports_held_parity_and_catches_another_margin(held, tmp_path):
    art, _, _, libs = held
    summary = verify(art, libs["held"], n_states=2000)
    assert summary.passed, summary.table()
    h = summary.held
    assert h is not None and h.hysteresis == MARGIN and h.pairs == 4 * summary.states
    assert h.kept > 20  # the margin matters on these states
    assert summary.rows[0].held_mismatches == 0
    assert "held selection: hysteresis 0.25" in summary.table()
    doc = summary.to_dict()
    assert doc["held"]["kept"] == h.kept and doc["rows"][0]["held_mismatches"] == 0
    other = dataclasses.replace(art, hysteresis=0.5)
    wrong = CPolicy(build_shared(write_c_header(other, tmp_path, "wrong"), "wrong"), "wrong")
    bad = verify(art, wrong, n_states=2000)
    assert not bad.passed and bad.rows[0].index_mismatches == 0  # only the held rule differs
    assert bad.rows[0].held_mismatches > 10


def test_int8_held_matches_its_emulation(held):
    art, _, _, libs = held
    states = verification_states(2000)
    ref = Reference.build(art, states, NumpyScheduler(art, int8=True).logits(states))
    mism, _ = ref.held(MARGIN).compare_c(libs["int8"])
    assert mism == 0


def test_c_scheduler_holds_in_closed_loop_like_the_torch_scheduler(held):
    art, _, _, libs = held
    ics = c.benchmark_ics()[:40]
    torch_traj = c.rollout(ics, art.scheduler())
    c_traj = c.rollout(ics, CScheduler(libs["held"]))
    mask = torch_traj.active_mask()
    assert np.mean(torch_traj.indices[mask] == c_traj.indices[mask]) > 0.999
    plain = c.rollout(ics, CScheduler(libs["plain"]))
    assert _switches(c_traj) < _switches(plain)  # holding switches less than the plain argmax


def _switches(traj) -> int:
    changed = np.diff(traj.indices, axis=1) != 0
    return int(changed[traj.active_mask()[:, 1:]].sum())


def test_onnx_carries_the_margin_as_metadata(held, tmp_path):
    art, plain, _, _ = held
    model = onnx.load(str(export_onnx(art, tmp_path / "h.onnx")))
    meta = {p.key: p.value for p in model.metadata_props}
    assert np.float32(meta["csched_hysteresis"]) == np.float32(MARGIN)
    assert onnx_metadata(plain, False, False)["csched_hysteresis"] == "0.0"
    assert json.loads(meta["controllers"]) == ["SM", "VF", "LQR"]
    assert [o.name for o in model.graph.output] == ["logits", "index"]  # the graph is unchanged


def _need_target():
    if missing_tools():
        pytest.skip(f"needs {', '.join(missing_tools())} (apt install gcc-arm-none-eabi ...)")


@pytest.mark.parametrize("kind", ["held", "int8"])
def test_cortex_m4f_held_parity_and_cost(held, kind):
    _need_target()
    art, _, headers, _ = held
    states = verification_states(1000)
    t = target_check(art, headers[kind], headers[kind].stem, kind == "int8", states)
    assert t.passed, t
    assert t.held_mismatches == 0 and t.nonfinite.violations == 0
    assert t.step_instructions is not None and t.step_held_instructions is not None
    assert t.instructions_per_inference < t.step_held_instructions < 1.2 * t.step_instructions
    step = target_size(headers[kind], headers[kind].stem, entry="step")
    assert step.flash <= t.flash < step.flash + 256 and t.stack < step.stack + 64
