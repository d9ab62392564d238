"""`csched-run POLICY --backend c|onnx|torch`: the scheduler closed loop in real time against the
local plant, with the control outcome and the deadline statistics."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from tqdm import tqdm

import csched as c
from csched.cli import run_cli
from csched.errors import ConfigError
from csched.iofiles import atomic_write_text

from .backends import as_artifact, backend_names, make_backend
from .closed_loop import ClosedLoopResult, injected_ticks, run_closed_loop
from .loop import HOLD, FixedStepLoop
from .realtime import RealtimeOptions
from .stats import json_safe, percentiles_us

PROG = "csched-run"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Run a scheduler policy closed loop in real time against the local plant "
        "simulation and report the control outcome and every deadline.",
    )
    p.add_argument("policy", type=Path, help="policy file (.pt) written by csched-train")
    p.add_argument("--backend", choices=backend_names(), default="c", help="default: c")
    p.add_argument("--period-ms", type=float, default=10.0, help="control period (default 10)")
    p.add_argument("--budget-ms", type=float, help="deadline after release (default: the period)")
    p.add_argument("--duration", type=float, default=60.0, help="seconds of real time (default 60)")
    p.add_argument(
        "--fallback",
        default=HOLD,
        help="output on a missed deadline: hold (the last output) or SM|VF|LQR (default hold)",
    )
    p.add_argument(
        "--max-misses", type=int, default=3, help="K consecutive misses raise a fault (default 3)"
    )
    p.add_argument("--stop-on-fault", action="store_true", help="end the run at the first fault")
    p.add_argument(
        "--spin-us", type=float, default=1000.0, help="spin before each release (µs, default 1000)"
    )
    p.add_argument("--inject-delay-ms", type=float, default=0.0, help="stall to inject (ms)")
    p.add_argument("--inject-every", type=int, help="stall ticks K-1, 2K-1, ... (with a delay)")
    p.add_argument("--cpu", type=int, help="pin the loop to this CPU")
    p.add_argument("--rt-priority", type=int, help="SCHED_FIFO priority 1..99 (needs privilege)")
    p.add_argument("--no-gc-freeze", action="store_true", help="leave the garbage collector on")
    p.add_argument("--ics", type=Path, help="initial conditions CSV (default: the benchmark set)")
    p.add_argument("--work-dir", type=Path, help="where the C/ONNX backends build (default: temp)")
    p.add_argument("--json", type=Path, help="write stats and outcome as JSON here")
    p.add_argument("--ticks", type=Path, help="write every tick as CSV here (times in ns from t0)")
    return p


def _report(res: ClosedLoopResult, backend: str, args: argparse.Namespace) -> dict:
    stats = res.loop.stats(backend)
    out = stats.to_dict()
    s = res.summary
    out["control"] = {
        "episodes": 0 if s is None else s.episodes,
        "failures": 0 if s is None else s.failures,
        "fail_rate": None if s is None else s.fail_rate,
        "mean_cost": None if s is None else s.mean_cost,
        "mean_cost_nonfail": None if s is None else s.mean_cost_nonfail,
        "switches_per_episode": None if s is None else s.switches_per_episode,
        "cost_T": c.CostParams().T,
        "partial_episode_steps": res.sim.partial_steps,
    }
    out["fallback_ticks"] = res.fallback_ticks
    out["fault_ticks"] = res.loop.fault_ticks
    out["stop_reason"] = res.loop.stop_reason
    out["realtime"] = res.loop.realtime
    out["policy"] = str(args.policy)
    if args.inject_every is not None:
        stalled = injected_ticks(len(res.loop.records) + res.loop.skipped, args.inject_every)
        position = {r.tick: i for i, r in enumerate(res.loop.records)}
        after = [
            [
                res.loop.records[position[k] + n].lateness_ns
                for k in stalled
                if k in position and position[k] + n < len(res.loop.records)
            ]
            for n in (1, 2)
        ]
        out["inject"] = {
            "delay_ms": args.inject_delay_ms,
            "every": args.inject_every,
            "ticks": len(stalled),
            "fallback_exactly_on_injected": res.fallback_ticks == stalled,
            "next_tick_lateness_us": percentiles_us(after[0]),
            "second_tick_lateness_us": percentiles_us(after[1]),
        }
    return out


def _print_outcome(res: ClosedLoopResult, out: dict) -> None:
    s = res.summary
    partial = res.sim.partial_steps
    if s is None:
        print(f"control  no episode finished ({partial} steps run)")
    else:
        print(
            f"control  episodes {s.episodes}   failures {s.failures} ({100 * s.fail_rate:.1f} %)   "
            f"mean J {s.mean_cost:.1f} (T = {s.cost_T})   switches/episode "
            f"{s.switches_per_episode:.1f}   (+ {partial} steps of an unfinished episode)"
        )
    fb = res.fallback_ticks
    shown = ", ".join(map(str, fb[:10])) + (" ..." if len(fb) > 10 else "")
    print(f"fallback on {len(fb)} tick(s){': ' + shown if fb else ''}")
    if "inject" in out:
        inj = out["inject"]
        print(
            f"inject   {inj['delay_ms']:g} ms on every {inj['every']}th tick ({inj['ticks']} "
            f"ticks); fallback exactly on them: "
            f"{'yes' if inj['fallback_exactly_on_injected'] else 'NO'}"
        )
        nxt, second = inj["next_tick_lateness_us"], inj["second_tick_lateness_us"]
        print(
            f"         lateness of the next tick run after a stall p50 {nxt['p50']:.0f} µs, "
            f"of the one after that p50 {second['p50']:.1f} / max {second['max']:.1f} µs"
        )
    print("realtime " + "; ".join(f"{k}: {v}" for k, v in res.loop.realtime.items()))
    print(f"stopped  {res.loop.stop_reason}")


def _main(argv: Sequence[str] | None) -> int:
    args = _parser().parse_args(argv)
    if args.duration <= 0:
        raise ConfigError(f"--duration must be > 0 s, got {args.duration}")
    if (args.inject_every is None) != (args.inject_delay_ms == 0):
        raise ConfigError("--inject-delay-ms and --inject-every go together")
    ics = c.load_ics(args.ics) if args.ics else None
    loop = FixedStepLoop(
        args.period_ms / 1e3,
        None if args.budget_ms is None else args.budget_ms / 1e3,
        fallback=args.fallback,
        max_misses=args.max_misses,
        stop_on_fault=args.stop_on_fault,
        spin_s=args.spin_us / 1e6,
        realtime=RealtimeOptions(args.cpu, args.rt_priority, not args.no_gc_freeze),
    )
    with tempfile.TemporaryDirectory(prefix="csched-run-") as tmp:
        work_dir = args.work_dir or Path(tmp)
        options = {} if args.backend == "torch" else {"work_dir": work_dir}
        artifact = as_artifact(args.policy)
        backend = make_backend(args.backend, artifact, **options)
        n_ticks = loop.ticks_for(args.duration)
        with tqdm(
            total=n_ticks,
            desc=f"{PROG} {args.backend}",
            unit="tick",
            file=sys.stderr,
            mininterval=1.0,
            leave=False,
        ) as bar:
            res = run_closed_loop(
                backend,
                loop,
                args.duration,
                ics,
                artifact.plant,
                artifact.gains,
                args.inject_delay_ms / 1e3,
                args.inject_every,
                on_tick=lambda rec: bar.update(1),
            )
    out = _report(res, backend.name, args)
    print(res.loop.stats(backend.name).table())
    _print_outcome(res, out)
    if args.json:
        atomic_write_text(args.json, json.dumps(json_safe(out), indent=2) + "\n")
        print(f"wrote {args.json}")
    if args.ticks:
        atomic_write_text(args.ticks, res.loop.ticks_csv())
        print(f"wrote {args.ticks}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `csched-run`."""
    return run_cli(PROG, _main, argv)
