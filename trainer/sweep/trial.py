"""One trial, as a Ray task runs it: `csched-train --config config.toml --out policy.pt` in a
private directory of whichever node it lands on, its files sent back to the driver as bytes.

Running the command itself (not a copy of it) keeps a trial identical to a run by hand: the
artifact records that very command and config, and the summary is `csched-train --json`'s.
The driver writes the files, so a cluster needs no shared file system."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import sys
import time
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from csched.scratch import remove_orphans, scratch_dir

CONFIG = "config.toml"
POLICY = "policy.pt"
SUMMARY = "summary.json"
LOG = "trial.log"
TRAIN_ARGS = ["--config", CONFIG, "--out", POLICY, "--no-progress", "--json", SUMMARY]
"""The trial's command line: `csched-train` + these, run in the trial directory."""
SCRATCH = "csched-trial-"
"""The prefix of a trial's private directory in the node's temp dir (`csched.scratch`)."""
MAX_FILE_BYTES = 64 * 1024 * 1024
"""A trial file larger than this is not shipped to the driver (trial.log names it)."""


@contextlib.contextmanager
def _output_to(path: Path) -> Iterator[None]:
    """Send this process's stdout and stderr (file descriptors 1 and 2) to `path`."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with path.open("ab") as fh:
        os.dup2(fh.fileno(), 1)
        os.dup2(fh.fileno(), 2)
        try:
            yield
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)


def _error_line(log: Path) -> str | None:
    """The one-line `csched-train: error: ...` the command printed, if any."""
    lines = log.read_text(errors="replace").splitlines() if log.exists() else []
    errors = [line for line in lines if line.startswith("csched-train: error: ")]
    return errors[-1].removeprefix("csched-train: error: ") if errors else None


def _collect(work: Path) -> dict[str, bytes]:
    """The trial directory's files by relative path (one too large is named in trial.log)."""
    paths = sorted(p for p in work.rglob("*") if p.is_file())
    large = [p for p in paths if p.stat().st_size > MAX_FILE_BYTES]
    with (work / LOG).open("a") as log:
        for p in large:
            log.write(f"csched-sweep: {p.relative_to(work)} is over {MAX_FILE_BYTES} bytes: "
                      "left on the node\n")  # fmt: skip
    return {p.relative_to(work).as_posix(): p.read_bytes() for p in paths if p not in large}


def run_trial(trial_id: str, config_toml: str) -> dict[str, Any]:
    """Train and benchmark one trial; returns status, error, wall time, summary and files.

    An exception in training is caught and returned as the trial's error (its traceback in
    trial.log); a killed or out-of-memory worker is seen by the driver instead."""
    from csched.trainer.cli import main as train_main

    t0 = time.perf_counter()
    error: str | None = None
    remove_orphans(SCRATCH)  # of trials whose worker was killed (a timeout, a cancelled sweep)
    with scratch_dir(SCRATCH) as work:
        (work / CONFIG).write_text(config_toml)
        with _output_to(work / LOG), contextlib.chdir(work):
            print(f"$ csched-train {' '.join(TRAIN_ARGS)}", flush=True)
            try:
                code = train_main(list(TRAIN_ARGS))
            except Exception as exc:
                traceback.print_exc()
                code, error = None, f"{type(exc).__name__}: {exc}"
        if code not in (0, None):
            error = _error_line(work / LOG) or f"csched-train exited with status {code}"
        summary_path = work / SUMMARY
        summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
        if error is None and summary is None:
            error = f"csched-train wrote no {SUMMARY}"
        files = _collect(work)
    return {
        "status": "ok" if error is None else "failed",
        "error": error,
        "wall_s": round(time.perf_counter() - t0, 2),
        "summary": summary,
        "files": files,
        "host": socket.gethostname(),
    }
