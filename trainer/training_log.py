"""The training log every trainer writes: a CSV row per update and, at the end, a learning-curve PNG
(score and curriculum difficulty over time); the previous run's log is replaced only at the end."""

from __future__ import annotations

import csv
import math
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING, Any

from csched.iofiles import atomic_path

from .callbacks import Callback, Record

if TYPE_CHECKING:
    from .base import Trainer


class TrainingLog(Callback):
    """CSV with the trainer's `log_fields`; PNG of `curve_keys` against `x_key` when done.

    Rows go to a temporary file beside the CSV (flushed as they come); `commit` renames it onto
    the CSV and draws the PNG, so a run that is killed never truncates the previous run's log.
    A record sent again with the same update count (the final validation) is merged into its row.
    With `commit_on_end=False` the caller commits after saving the policy (as `csched-train`
    does), so a policy file and its log always belong together. `earlier` is the log of the run
    a resumed trainer continues (`continues_run`): its rows up to the resume point come first,
    so the log reads as one run's.
    """

    def __init__(
        self,
        csv_path: str | Path,
        png_path: str | Path | None = None,
        commit_on_end: bool = True,
        earlier: str | Path | None = None,
    ) -> None:
        self.csv_path = Path(csv_path)
        self.earlier = Path(earlier) if earlier else None
        self.png_path = Path(png_path) if png_path else None
        self.commit_on_end = commit_on_end
        self.rows: list[Record] = []
        self._fh: Any = None
        self._writer: csv.DictWriter | None = None
        self._pending: Record | None = None
        self._stack: ExitStack | None = None
        self.kept: Any = None  # the update (x value) whose candidate the trainer kept

    def on_start(self, trainer: Trainer) -> None:
        self.fields = list(trainer.log_fields)
        self.x_key = trainer.x_key
        self.curve_keys = list(trainer.curve_keys)
        self.title = f"{trainer.algorithm} (seed {trainer.seed})"
        self.discard()
        self._stack = ExitStack()
        tmp = self._stack.enter_context(atomic_path(self.csv_path))
        self._fh = self._stack.enter_context(tmp.open("w", newline=""))
        self._writer = csv.DictWriter(self._fh, self.fields, extrasaction="ignore")
        self._writer.writeheader()
        if getattr(trainer, "continues_run", False):
            for row in self._earlier_rows(trainer.progress_start()):
                self._writer.writerow(row)
                self.rows.append({k: _number(v) for k, v in row.items()})

    def _earlier_rows(self, upto: int) -> list[dict[str, str]]:
        """The earlier log's rows up to update `upto`, as written (none when it is missing; a
        row whose update count is not a number is left out)."""
        if self.earlier is None or not self.earlier.is_file():
            return []
        with self.earlier.open(newline="", errors="replace") as fh:
            rows = list(csv.DictReader(fh))
        return [
            r
            for r in rows
            if isinstance(x := _number(r.get(self.x_key)), int | float) and x <= upto
        ]

    def on_update(self, trainer: Trainer, record: Record) -> bool:
        pending = self._pending
        if pending is not None and pending.get(self.x_key) == record.get(self.x_key):
            pending.update(record)
            return True
        self._write_pending()
        self._pending = dict(record)
        self.rows.append(self._pending)
        return True

    def _write_pending(self) -> None:
        if self._pending is not None and self._writer is not None:
            self._writer.writerow({k: _fmt(self._pending.get(k)) for k in self.fields})
            self._fh.flush()
        self._pending = None

    def on_end(self, trainer: Trainer) -> None:
        best = getattr(getattr(trainer, "keeper", None), "best", None)
        self.kept = None if best is None else best.get(self.x_key)
        self._write_pending()
        if self.commit_on_end:
            self.commit()

    def commit(self) -> None:
        """Move the rows onto the CSV path and draw the learning curve."""
        self._write_pending()
        if self._stack is not None:
            self._stack.close()  # closes the file, then renames it onto csv_path
            self._stack = None
        if self.png_path is not None and self.rows:
            plot_learning_curve(
                self.rows, self.x_key, self.curve_keys, self.png_path, self.title, self.kept
            )

    def discard(self) -> None:
        """Drop the rows written so far (the previous CSV stays as it was)."""
        if self._stack is not None:
            stack, self._stack = self._stack, None
            stack.__exit__(_Discarded, _Discarded(), None)


class _Discarded(Exception):
    """Thrown into the temporary file's context so it is removed, not renamed."""


def _number(text: str | None) -> Any:
    """A CSV cell back as a number where it is one (None where empty)."""
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:
        return text
    return int(value) if value.is_integer() and "." not in text and "e" not in text else value


def _fmt(value: Any) -> Any:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return "" if value is None else value


def plot_learning_curve(
    rows: list[Record],
    x_key: str,
    curve_keys: list[str],
    path: str | Path,
    title: str,
    kept: float | None = None,
) -> Path:
    """Score curves (left axis) and difficulty (right axis) against `x_key`, as a PNG, with the
    update whose candidate was kept marked; the legend sits below the axes, off the data."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for key in curve_keys:
        pts = [(r[x_key], r[key]) for r in rows if r.get(key) is not None]
        pts = [(x, y) for x, y in pts if not (isinstance(y, float) and math.isnan(y))]
        if pts:
            xs, ys = zip(*pts, strict=True)
            ax.plot(xs, ys, label=key, marker="." if len(pts) < 50 else None)
    if kept is not None:
        ax.axvline(kept, color="tab:red", ls="--", lw=1, label=f"kept: {x_key} {kept:g}")
    ax.set_xlabel(x_key)
    ax.set_ylabel("score")
    ax.grid(alpha=0.3)
    handles = ax.get_legend_handles_labels()[0]
    if any("difficulty" in r for r in rows):
        ax2 = ax.twinx()
        with_d = [r for r in rows if r.get("difficulty") is not None]
        ax2.plot(
            [r[x_key] for r in with_d],
            [float(r["difficulty"]) for r in with_d],
            "k:",
            lw=1,
            label="difficulty",
        )
        ax2.set_ylabel("curriculum difficulty")
        ax2.set_ylim(0, 1.05)
        handles += ax2.get_legend_handles_labels()[0]
    ax.set_title(title)
    if handles:
        columns = min(len(handles), 4)
        rows_of_legend = -(-len(handles) // columns)
        fig.legend(handles=handles, loc="lower center", ncol=columns, fontsize=8, frameon=False)
        fig.tight_layout(rect=(0, 0.02 + 0.045 * rows_of_legend, 1, 1))
    else:
        fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return Path(path)
