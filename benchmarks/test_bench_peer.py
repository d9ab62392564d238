"""csched vs emlearn on the same weights, same Cortex-M4F (QEMU mps2-an386), same flags (-Os):
instructions per forward + argmax, flash, stack and argmax agreement, side by side.

Goal: csched at least 3x fewer instructions than emlearn on both shipped DAgger networks.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import csched as c
from csched.export.cortexm import missing_tools
from csched.export.states import verification_states
from csched.observation import observe

pytest.importorskip("emlearn")
pytest.importorskip("sklearn")
import peer  # benchmarks/peer.py: needs emlearn and scikit-learn, imported after the skips

MODELS = Path(__file__).resolve().parents[1] / "models"
RATIO_GOAL = 3.0
N_OBS = 500

pytestmark = [
    pytest.mark.needs_tool,
    pytest.mark.skipif(
        bool(missing_tools()),
        reason="needs gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm",
    ),
]


@pytest.mark.parametrize("model", ["dagger.pt", "dagger16.pt"])
def test_csched_against_emlearn_on_the_m4f(benchmark, model):
    art = c.load_policy(MODELS / model)
    obs = observe(verification_states(N_OBS)[:N_OBS], art.plant)
    ours, theirs, host = benchmark.pedantic(peer.compare, (art, obs), rounds=1, iterations=1)
    ratio = theirs.instructions / ours.instructions
    benchmark.extra_info.update(
        csched_instructions=round(ours.instructions),
        emlearn_instructions=round(theirs.instructions),
        ratio=round(ratio, 2),
        csched_flash=ours.flash,
        emlearn_flash=theirs.flash,
        csched_stack=ours.stack,
        emlearn_stack=theirs.stack,
        csched_agreement=ours.agreement,
        emlearn_agreement=theirs.agreement,
        sklearn_agreement=host,
    )
    print(
        f"\n{model}: instructions csched {ours.instructions:.0f} / emlearn "
        f"{theirs.instructions:.0f} ({ratio:.1f}x); flash {ours.flash} / {theirs.flash} B; "
        f"stack {ours.stack} / {theirs.stack} B; argmax agreement {ours.agreement:.3f} / "
        f"{theirs.agreement:.3f} (scikit-learn on the host {host:.3f})"
    )
    assert host >= 0.99 and ours.agreement >= 0.99 and theirs.agreement >= 0.99
    assert ratio >= RATIO_GOAL
