"""Parity proof: torch vs onnxruntime vs the compiled C on benchmark-distribution and edge states.

Index agreement must be 100 % outside ties (top-two torch logit gap < TIE_GAP, counted and
reported), outputs within LOGIT_TOL, controller forces within FORCE_TOL newtons. The int8 header
is checked against its numpy emulation and reported against the float policy, in closed loop too.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from csched.artifact import PolicyArtifact
from csched.controllers import controller_force
from csched.initial import BENCHMARK_HIGH, BENCHMARK_LOW, benchmark_ics
from csched.metrics import summarize
from csched.observation import observe
from csched.params import CONTROLLERS
from csched.rollout import rollout

from .cbuild import CPolicy, CScheduler
from .cheader import DEFAULT_PREFIX
from .cortexm import MACHINE as MACHINE_NAME
from .cortexm import run_on_target
from .weights import NumpyScheduler, source_sha256

TIE_GAP = 1e-5
LOGIT_TOL = 1e-4
FORCE_TOL = 1e-4
N_STATES = 10_000
VERIFY_SEED = 5
TARGET_STATES = 1000
INT8_AGREEMENT_GOAL = 0.995
INT8_FAILURE_GOAL = 1.0
"""int8 may add at most this many percentage points of benchmark failures."""


def edge_states(plant) -> np.ndarray:
    """Zeros, the benchmark box corners, the plant's bounds, |cos theta| < 1e-3 and theta = pi."""
    box = np.array(list(itertools.product(*zip(BENCHMARK_LOW, BENCHMARK_HIGH, strict=True))))
    half = math.pi / 2
    limits = np.array([plant.x_max, plant.v_max, plant.theta_fail, plant.dtheta_max])
    bounds = np.array(list(itertools.product(*((-v, v) for v in limits))))
    horizontal = [
        [x, dx, sign * half + off, dth]
        for sign in (-1, 1)
        for off in (0.0, 1e-4, -5e-4, 9e-4, 2e-3, -5e-3)
        for x, dx, dth in ((0.0, 0.0, 0.0), (0.5, -1.0, 2.0), (-1.5, 2.0, -8.0))
    ]
    other = [[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, math.pi, 0.0], [0.0, 0.0, -math.pi, 0.0]]
    return np.concatenate([np.array(other), box, bounds, np.array(horizontal)])


def verification_states(n: int = N_STATES, seed: int = VERIFY_SEED, plant=None) -> np.ndarray:
    """n states uniform in the benchmark box plus the edge cases, rounded to float32 (the C's type)."""
    from csched.plant import DEFAULT_PLANT

    rng = np.random.default_rng(seed)
    states = rng.uniform(BENCHMARK_LOW, BENCHMARK_HIGH, (n, 4))
    both = np.concatenate([states, edge_states(plant or DEFAULT_PLANT)])
    return both.astype(np.float32).astype(np.float64)


@dataclass
class BackendRow:
    """One implementation compared with torch."""

    backend: str
    states: int
    index_mismatches: int  # outside ties: must be 0
    tie_mismatches: int  # inside ties: reported, allowed
    max_output_diff: float
    max_force_diff: float
    passed: bool


@dataclass
class Int8Report:
    """The int8 header against its numpy emulation and against the float policy."""

    c_vs_emulation_max_diff: float | None
    c_vs_emulation_mismatches: int | None
    agreement_vs_float: float  # on the benchmark-distribution states
    float_failures: int
    int8_failures: int
    episodes: int
    flash_bytes: dict[str, int] = field(default_factory=dict)

    @property
    def failure_points(self) -> float:
        """int8 failures minus float failures, in percentage points of the benchmark."""
        return 100.0 * (self.int8_failures - self.float_failures) / self.episodes

    @property
    def passed(self) -> bool:
        c_ok = self.c_vs_emulation_max_diff is None or (
            self.c_vs_emulation_max_diff <= LOGIT_TOL and self.c_vs_emulation_mismatches == 0
        )
        return c_ok and self.failure_points <= INT8_FAILURE_GOAL


@dataclass
class TargetCheck:
    """The header run on a Cortex-M4F under QEMU, against the Python reference."""

    header: str
    states: int
    index_mismatches: int
    tie_mismatches: int
    max_output_diff: float
    instructions_per_inference: float
    flash: int
    text: int
    rodata: int
    stack: int

    @property
    def passed(self) -> bool:
        return self.index_mismatches == 0 and self.max_output_diff <= LOGIT_TOL


@dataclass
class VerifySummary:
    """What `verify` found; `passed` is the export's go/no-go."""

    policy: str
    sha256: str
    action_kind: str
    states: int
    edge_states: int
    ties: int
    rows: list[BackendRow]
    controller_force_diff: float | None
    int8: Int8Report | None = None
    target: TargetCheck | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        rows_ok = all(r.passed for r in self.rows)
        force_ok = self.controller_force_diff is None or self.controller_force_diff <= FORCE_TOL
        int8_ok = self.int8 is None or self.int8.passed
        return rows_ok and force_ok and int8_ok and (self.target is None or self.target.passed)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["passed"] = self.passed
        if self.target is not None:
            d["target"]["passed"] = self.target.passed
        if self.int8 is not None:
            d["int8"]["failure_points"] = self.int8.failure_points
            d["int8"]["passed"] = self.int8.passed
        return d

    def table(self) -> str:
        """A plain-text report for the terminal."""
        out = "output" if self.action_kind == "force" else "logit"
        lines = [
            f"parity of {self.policy} ({self.action_kind} policy, sha256 {self.sha256[:12]}): "
            f"{self.states} states ({self.edge_states} edge cases), "
            f"{self.ties} ties (top-two gap < {TIE_GAP:g})",
            f"{'backend':<22}{'index mism.':>12}{'tie mism.':>10}"
            f"{'max ' + out + ' diff':>17}{'max force diff':>16}  result",
        ]
        for r in self.rows:
            lines.append(
                f"{r.backend:<22}{r.index_mismatches:>12}{r.tie_mismatches:>10}"
                f"{r.max_output_diff:>17.2e}{r.max_force_diff:>16.2e}  "
                f"{'ok' if r.passed else 'FAIL'}"
            )
        if self.controller_force_diff is not None:
            ok = "ok" if self.controller_force_diff <= FORCE_TOL else "FAIL"
            lines.append(
                f"C controller laws (SM, VF, LQR, invalid) vs csched.controllers: "
                f"max |du| {self.controller_force_diff:.2e} N  {ok}"
            )
        if self.int8 is not None:
            q = self.int8
            if q.c_vs_emulation_max_diff is not None:
                lines.append(
                    f"int8 C vs numpy emulation: max diff {q.c_vs_emulation_max_diff:.2e}, "
                    f"{q.c_vs_emulation_mismatches} index mismatches"
                )
            goal = "goal met" if q.agreement_vs_float >= INT8_AGREEMENT_GOAL else "below goal"
            lines.append(
                f"int8 vs float: index agreement {100 * q.agreement_vs_float:.2f} % "
                f"(goal >= {100 * INT8_AGREEMENT_GOAL:.1f} %, {goal}); benchmark failures "
                f"{q.int8_failures}/{q.episodes} vs float {q.float_failures}/{q.episodes} "
                f"({q.failure_points:+.1f} points, limit +{INT8_FAILURE_GOAL:g})"
            )
            if q.flash_bytes:
                lines.append(
                    "Cortex-M4F flash (text+rodata): "
                    + ", ".join(f"{k} {v} B" for k, v in q.flash_bytes.items())
                )
        if self.target is not None:
            t = self.target
            lines.append(
                f"Cortex-M4F (QEMU {MACHINE_NAME}, {t.header}): {t.states} states, "
                f"{t.index_mismatches} index mismatches ({t.tie_mismatches} in ties), max {out} "
                f"diff {t.max_output_diff:.2e}; {t.instructions_per_inference:.0f} instructions "
                f"per inference; flash {t.flash} B (text {t.text} + rodata {t.rodata}), "
                f"stack {t.stack} B  {'ok' if t.passed else 'FAIL'}"
            )
        lines += self.notes
        lines.append("PASSED" if self.passed else "FAILED")
        return "\n".join(lines)


def _torch_outputs(artifact: PolicyArtifact, obs: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return artifact.policy.eval()(torch.from_numpy(obs)).numpy()


def _ties(logits: np.ndarray) -> np.ndarray:
    if logits.shape[1] < 2:
        return np.zeros(logits.shape[0], bool)
    top = np.sort(logits, axis=1)
    return (top[:, -1] - top[:, -2]) < TIE_GAP


def _row(
    backend: str,
    ref_out: np.ndarray,
    ties: np.ndarray,
    out: np.ndarray,
    index: np.ndarray | None,
    force_diff: float,
    tol: float = LOGIT_TOL,
) -> BackendRow:
    diff = float(np.abs(out.astype(np.float64) - ref_out).max())
    if index is None:
        mism, tie_mism = 0, 0
    else:
        wrong = index != np.argmax(ref_out, axis=1)
        mism, tie_mism = int((wrong & ~ties).sum()), int((wrong & ties).sum())
    ok = mism == 0 and diff <= tol and force_diff <= FORCE_TOL
    return BackendRow(backend, len(out), mism, tie_mism, diff, force_diff, ok)


def _onnx_outputs(path: Path, states: np.ndarray, obs: np.ndarray) -> tuple[str, list[np.ndarray]]:
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    name = sess.get_inputs()[0].name
    feed = states.astype(np.float32) if name == "state" else obs
    return name, sess.run(None, {name: feed})


def target_check(
    artifact: PolicyArtifact,
    header: Path,
    prefix: str,
    int8: bool,
    states: np.ndarray,
    work_dir: Path | None = None,
) -> TargetCheck:
    """Run `header` on the Cortex-M4F for `states`; compare with torch (or the int8 emulation)."""
    run = run_on_target(header, states, prefix, work_dir)
    obs = observe(states, artifact.plant)
    if int8:
        ref = NumpyScheduler(artifact, int8=True).logits(states).astype(np.float64)
    else:
        ref = _torch_outputs(artifact, obs).astype(np.float64)
    diff = float(np.abs(run.outputs - ref).max())
    mism = tie_mism = 0
    if artifact.action_kind == "index":
        wrong = run.indices != np.argmax(ref, axis=1)
        ties = _ties(ref)
        mism, tie_mism = int((wrong & ~ties).sum()), int((wrong & ties).sum())
    sz = run.size
    return TargetCheck(
        header.name,
        len(states),
        mism,
        tie_mism,
        diff,
        run.instructions_per_inference,
        sz.flash,
        sz.text,
        sz.rodata,
        sz.stack,
    )


def verify(
    artifact: PolicyArtifact,
    c_policy: CPolicy | None = None,
    onnx_paths: list[Path] | tuple[Path, ...] = (),
    n_states: int = N_STATES,
    seed: int = VERIFY_SEED,
    int8_c_policy: CPolicy | None = None,
    int8: bool = False,
    target_header: Path | None = None,
    target_prefix: str = DEFAULT_PREFIX,
    target_states: int = TARGET_STATES,
) -> VerifySummary:
    """Compare every given backend with torch on `n_states` + edge states; see the module doc.

    `target_header` also runs that header on the Cortex-M4F (QEMU) for `target_states` of the
    benchmark-distribution states plus the edge cases; it is the int8 header when `int8`.
    """
    states = verification_states(n_states, seed, artifact.plant)
    obs = observe(states, artifact.plant)
    ref = _torch_outputs(artifact, obs).astype(np.float64)
    force_kind = artifact.action_kind == "force"
    ties = _ties(ref) if not force_kind else np.zeros(len(states), bool)
    f_max = artifact.plant.f_max
    ref_force = f_max * np.tanh(ref[:, 0]) if force_kind else None
    rows: list[BackendRow] = []
    controller_diff = None
    for path in onnx_paths:
        name, outs = _onnx_outputs(Path(path), states, obs)
        label = f"onnxruntime ({name})"
        if force_kind:
            fd = float(np.abs(outs[0][:, 0] - ref_force).max())
            rows.append(_row(label, ref_force[:, None], ties, outs[0], None, fd, FORCE_TOL))
        else:
            rows.append(_row(label, ref, ties, outs[0], outs[1], 0.0))
    if c_policy is not None:
        c_out = c_policy.logits_batch(c_policy.observe_batch(states))
        index, force = c_policy.step_batch(states)
        if force_kind:
            fd = float(np.abs(force - ref_force).max())
            rows.append(_row("C (gcc, ctypes)", ref, ties, c_out, None, fd))
        else:
            ok = ~ties
            py_force = controller_force(
                states, np.argmax(ref, axis=1), artifact.gains, artifact.plant
            )
            fd = float(np.abs(force[ok] - py_force[ok]).max()) if ok.any() else 0.0
            rows.append(_row("C (gcc, ctypes)", ref, ties, c_out, index, fd))
        controller_diff = max(
            float(
                np.abs(
                    c_policy.force_batch(np.full(len(states), i), states)
                    - controller_force(states, i, artifact.gains, artifact.plant)
                ).max()
            )
            for i in (-1, *range(len(CONTROLLERS)), len(CONTROLLERS))
        )
    report = (
        int8_report(artifact, int8_c_policy, states, c_policy) if int8 or int8_c_policy else None
    )
    target = None
    if target_header is not None:
        pick = np.r_[np.arange(min(target_states, n_states)), np.arange(n_states, len(states))]
        target = target_check(
            artifact,
            Path(target_header),
            target_prefix,
            int8 or int8_c_policy is not None,
            states[pick],
        )
    return VerifySummary(
        artifact.name,
        source_sha256(artifact),
        artifact.action_kind,
        len(states),
        len(states) - n_states,
        int(ties.sum()),
        rows,
        controller_diff,
        report,
        target,
    )


def int8_report(
    artifact: PolicyArtifact,
    c_policy: CPolicy | None,
    states: np.ndarray,
    float_c_policy: CPolicy | None = None,
) -> Int8Report:
    """int8 vs float on `states` and in closed loop on the benchmark; the int8 C vs its emulation.

    The closed loop runs the compiled C when given (the code that ships), else the numpy emulation.
    """
    q = NumpyScheduler(artifact, int8=True)
    f = NumpyScheduler(artifact, int8=False)
    q_out = q.logits(states)
    if artifact.action_kind == "force":
        agree = float(np.mean(np.abs(q(states) - f(states)) <= 0.01 * artifact.plant.f_max))
    else:
        agree = float(np.mean(np.argmax(q_out, 1) == np.argmax(f.logits(states), 1)))
    c_diff, c_mism = None, None
    if c_policy is not None:
        c_out = c_policy.logits_batch(c_policy.observe_batch(states))
        c_diff = float(np.abs(c_out - q_out).max())
        if artifact.action_kind == "force":
            c_mism = 0
        else:
            tie = _ties(q_out.astype(np.float64))
            c_mism = int(((c_policy.select_batch(states) != np.argmax(q_out, 1)) & ~tie).sum())
    ics = benchmark_ics()
    kw = {"plant": artifact.plant, "gains": artifact.gains}
    q_loop = CScheduler(c_policy, "int8-c") if c_policy is not None else q
    f_loop = CScheduler(float_c_policy, "float-c") if float_c_policy is not None else f
    float_fail = summarize(rollout(ics, f_loop, **kw)).failures
    int8_fail = summarize(rollout(ics, q_loop, **kw)).failures
    return Int8Report(c_diff, c_mism, agree, int(float_fail), int(int8_fail), len(ics))
