"""The sweep's results: one row per trial (kept in DIR/trials/<id>/result.json, the mark of a
finished trial), a summary per configuration over its seeds (mean and 95 % CI of benchmark
failures and of mean J, `csched.metrics.mean_ci95`), DIR/results.json and DIR/results.csv,
and the table printed at the end."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import shutil
import stat
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from csched.errors import ConfigError, CschedError
from csched.iofiles import atomic_write_bytes, atomic_write_text, json_safe
from csched.metrics import mean_ci95

from .spec import Sweep, Trial, show
from .trial import POLICY

OK, FAILED, RUNNING, INTERRUPTED, NOT_RUN = "ok", "failed", "running", "interrupted", "not run"
BASELINES = ("vf", "heuristic")
"""The benchmark figures of VF alone and the heuristic each trial's summary carries."""
RESULT = "result.json"
DIGESTS = ("policy_sha256", "policy_digest")
"""What a finished trial's row records of its policy: the file's sha256 and its content digest."""
TRIALS = "trials"
CSV_FIELDS = ("trial", "configuration", "status", "failures", "episodes", "fail_rate",
              "mean_cost", "switches_per_episode", "beats_vf", "beats_heuristic", "updates",
              "update_unit", "train_s", "wall_s", "host", "reused", "error")  # fmt: skip


def trial_dir(out: Path, trial: Trial) -> Path:
    """DIR/trials/<id>; ConfigError when it or DIR/trials is a symbolic link (writing through it
    would put the trial's files outside DIR)."""
    directory = out / TRIALS / trial.id
    for path in (directory.parent, directory):
        if path.is_symlink():
            raise ConfigError(
                f"{path} is a symbolic link; csched-sweep writes only inside --out: remove the "
                "link (its target is left alone) and run again"
            )
    return directory


def _doc_digest(doc: Mapping[str, Any]) -> str:
    """sha256 of a result.json document without its own `digest` (keys sorted)."""
    body = {k: v for k, v in doc.items() if k != "digest"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _regular_file(path: Path) -> bool:
    """A regular file, not a link to one."""
    try:
        return stat.S_ISREG(path.lstat().st_mode)
    except OSError:
        return False


def trial_row(trial: Trial, outcome: Mapping[str, Any]) -> dict[str, Any]:
    """The results row of a trial from what its task returned (or why it has no result)."""
    summary = outcome.get("summary") or {}
    bench = summary.get("benchmark") or {}
    policy = bench.get("policy") or {}
    updates = summary.get("updates") or {}
    return {
        "trial": trial.id,
        "configuration": trial.configuration,
        "overrides": dict(trial.values),
        "algorithm": trial.config.algorithm,
        "seed": trial.config.seed,
        "status": outcome["status"],
        "error": outcome.get("error"),
        "failures": policy.get("failures"),
        "episodes": policy.get("episodes"),
        "fail_rate": policy.get("fail_rate"),
        "mean_cost": policy.get("mean_cost"),
        "switches_per_episode": policy.get("switches_per_episode"),
        "beats_vf": bench.get("beats_vf"),
        "beats_heuristic": bench.get("beats_heuristic"),
        "updates": updates.get("count"),
        "update_unit": updates.get("unit"),
        "train_s": summary.get("elapsed_s"),
        "wall_s": outcome.get("wall_s"),
        "host": outcome.get("host"),
        "reused": False,
        "baselines": {k: bench[k] for k in BASELINES if k in bench} or None,
    }


def record_trial(out: Path, trial: Trial, outcome: Mapping[str, Any]) -> dict[str, Any]:
    """Write a trial's files and then its result.json (so a directory holding result.json is
    complete); returns its row. A previous attempt's files are removed first."""
    directory = trial_dir(out, trial)
    shutil.rmtree(directory, ignore_errors=True)
    directory.mkdir(parents=True, exist_ok=True)
    for name, data in (outcome.get("files") or {}).items():
        target = (directory / name).resolve()
        if directory.resolve() in target.parents:  # a file name never leaves the trial directory
            atomic_write_bytes(target, data)
    row = trial_row(trial, outcome)
    if _regular_file(directory / POLICY):
        from csched.artifact import load_policy_file  # torch: not before the arguments are checked

        try:
            art = load_policy_file(directory / POLICY)
        except CschedError as exc:  # a trial whose policy does not load did not succeed
            row |= {"status": FAILED, "error": f"its policy does not load: {exc}"}
        else:
            row |= dict(zip(DIGESTS, (art.sha256, art.digest), strict=True))
    doc: dict[str, Any] = json_safe({**row, "config": trial.config.to_dict()})  # type: ignore[assignment]
    doc["digest"] = _doc_digest(doc)
    atomic_write_text(directory / RESULT, json.dumps(doc, indent=2) + "\n")
    return row


def finished_row(out: Path, trial: Trial) -> tuple[dict[str, Any] | None, str | None]:
    """The row of a trial an earlier run finished, and None; or None and why it has to run
    again (None too when it never finished).

    Kept only when result.json says ok and matches its own digest, and the policy is a regular
    file in the trial directory whose sha256 and content digest are the ones result.json
    recorded, and that loads (`csched.artifact.load_policy_file`)."""
    directory = trial_dir(out, trial)
    try:
        doc = json.loads((directory / RESULT).read_text())
    except (OSError, ValueError):
        return None, None
    if not isinstance(doc, dict) or doc.get("trial") != trial.id or doc.get("status") != OK:
        return None, None
    if doc.get("digest") != _doc_digest(doc):
        return None, f"{directory / RESULT} was edited (its digest does not match)"
    policy = directory / POLICY
    if not _regular_file(policy):
        return None, f"{policy} is missing or not a regular file"
    from csched.artifact import load_policy_file  # torch: not before the arguments are checked

    try:
        art = load_policy_file(policy)
    except CschedError as exc:
        return None, str(exc)
    if [art.sha256, art.digest] != [doc.get(k) for k in DIGESTS]:
        return None, f"{policy} is not the policy {RESULT} recorded (digest differs)"
    row = {k: doc.get(k) for k in [*trial_row(trial, {"status": OK}), *DIGESTS]}
    row["reused"] = True
    return row, None


def placeholder_row(trial: Trial, status: str) -> dict[str, Any]:
    """The row of a trial with no result: running, interrupted while running, or not run."""
    return trial_row(trial, {"status": status})


# --- the summary over seeds -----------------------------------------------------------------
def _stat(values: list[float]) -> dict[str, Any]:
    mean, lo, hi = mean_ci95(np.asarray(values, dtype=float))
    return {"mean": mean, "ci95": [lo, hi], "values": values}


def summarize(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per configuration (in grid order): trials, finished seeds, and the mean and 95 % CI of
    benchmark failures and mean J over the finished seeds."""
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(row["configuration"], []).append(row)
    out = []
    for label, members in groups.items():
        done = [r for r in members if r["status"] == OK and r["failures"] is not None]
        first = members[0]["overrides"]
        out.append({
            "configuration": label,
            "overrides": {k: v for k, v in first.items() if k != "seed"},
            "trials": len(members),
            "ok": len(done),
            "failed": sum(r["status"] == FAILED for r in members),
            "seeds": [r["seed"] for r in done],
            "failures": _stat([float(r["failures"]) for r in done]),
            "mean_cost": _stat([float(r["mean_cost"]) for r in done]),
            "switches_per_episode": _stat([float(r["switches_per_episode"]) for r in done]),
            "episodes": done[0]["episodes"] if done else None,
        })  # fmt: skip
    return out


def counts(rows: Iterable[Mapping[str, Any]]) -> dict[str, int]:
    rows = list(rows)
    return {
        "trials": len(rows),
        "ok": sum(r["status"] == OK for r in rows),
        "failed": sum(r["status"] == FAILED for r in rows),
        "reused": sum(bool(r["reused"]) for r in rows),
        "unfinished": sum(r["status"] in (RUNNING, INTERRUPTED, NOT_RUN) for r in rows),
    }


def document(sweep: Sweep, out: Path, rows: list[dict[str, Any]], **meta: Any) -> dict[str, Any]:
    """The results.json document."""
    baselines = next((r["baselines"] for r in rows if r.get("baselines")), None)
    return {
        "sweep": str(sweep.path),
        "out": str(out),
        "grid": sweep.grid_keys,
        "counts": counts(rows),
        **meta,
        "baselines": baselines,
        "configurations": summarize(rows),
        "trials": rows,
    }


def csv_text(sweep: Sweep, rows: list[dict[str, Any]]) -> str:
    """results.csv: one row per trial, one column per grid key."""
    keys = sweep.grid_keys
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow([CSV_FIELDS[0], CSV_FIELDS[1], *keys, *CSV_FIELDS[2:]])
    for row in rows:
        grid = [show(row["overrides"].get(k, "")) for k in keys]
        rest = ["" if row[f] is None else row[f] for f in CSV_FIELDS[2:]]
        writer.writerow([row["trial"], row["configuration"], *grid, *rest])
    return buf.getvalue()


def write_results(out: Path, sweep: Sweep, doc: Mapping[str, Any]) -> None:
    """DIR/results.json and DIR/results.csv, atomically."""
    atomic_write_text(out / "results.json", json.dumps(json_safe(doc), indent=2) + "\n")
    atomic_write_text(out / "results.csv", csv_text(sweep, doc["trials"]))


# --- the table --------------------------------------------------------------------------------
def _num(value: Any, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def _ci(stat: Mapping[str, Any], fmt: str) -> str:
    if not stat["values"]:
        return "-"
    lo, hi = stat["ci95"]
    return f"{stat['mean']:{fmt}} [{lo:{fmt}}, {hi:{fmt}}]"


MIN_SEEDS = 3
"""Below this many finished seeds a configuration's CI is flagged as saying little."""


def format_table(doc: Mapping[str, Any]) -> str:
    """Trials, then configurations over seeds, then the errors of failed trials."""
    rows = doc["trials"]
    width = max([len("trial"), *(len(r["trial"]) for r in rows)])
    lines = [f"{'trial':<{width}}  {'status':<11} {'failures':>9} {'mean J':>9} "
             f"{'switches/ep':>11} {'wall s':>7}"]  # fmt: skip
    for r in rows:
        fails = "-" if r["failures"] is None else f"{r['failures']}/{r['episodes']}"
        status = r["status"] + (" (kept)" if r["reused"] else "")
        lines.append(f"{r['trial']:<{width}}  {status:<11} {fails:>9} "
                     f"{_num(r['mean_cost'], '.2f'):>9} "
                     f"{_num(r['switches_per_episode'], '.2f'):>11} "
                     f"{_num(r['wall_s'], '.0f'):>7}")  # fmt: skip
    configs = doc["configurations"]
    cwidth = max(
        [len("configuration"), len("  the heuristic"), *(len(c["configuration"]) for c in configs)]
    )
    lines += ["", f"{'configuration':<{cwidth}}  {'seeds':>5}  {'failures: mean [95 % CI]':<26}"
              f"{'mean J: mean [95 % CI]':<28}{'switches/ep':>11}"]  # fmt: skip
    for cfg in configs:
        seeds = f"{cfg['ok']}/{cfg['trials']}"
        sw = cfg["switches_per_episode"]
        lines.append(f"{cfg['configuration']:<{cwidth}}  {seeds:>5}  "
                     f"{_ci(cfg['failures'], '.1f'):<26}{_ci(cfg['mean_cost'], '.1f'):<28}"
                     f"{_num(sw['mean'] if sw['values'] else None, '.2f'):>11}")  # fmt: skip
    for name, label in (("vf", "VF alone"), ("heuristic", "the heuristic")):
        ref = (doc.get("baselines") or {}).get(name)
        if ref:
            lines.append(f"{'  ' + label:<{cwidth}}  {'-':>5}  {ref['failures']:<26.1f}"
                         f"{ref['mean_cost']:<28.1f}{ref['switches_per_episode']:>11.2f}")  # fmt: skip
    episodes = next((c["episodes"] for c in configs if c["episodes"]), None)
    if episodes:
        lines.append(
            f"(failures of {episodes} benchmark episodes; mean J with the failure penalty)"
        )
    few = [f"{cfg['configuration']} ({cfg['ok']})" for cfg in configs if 0 < cfg["ok"] < MIN_SEEDS]
    if few:
        lines.append(
            f"warning: fewer than {MIN_SEEDS} seeds finished for {', '.join(few)}: a 95 % CI over "
            "2 seeds uses t = 12.7 (over 1 there is none); run more seeds before comparing"
        )
    failed = [r for r in rows if r["status"] == FAILED]
    if failed:
        lines.append("")
        lines += [f"failed: {r['trial']}: {r['error']}" for r in failed]
    return "\n".join(lines)
