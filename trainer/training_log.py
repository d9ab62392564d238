"""The training log every trainer writes: a CSV row per update (flushed, so an interrupted run keeps
its rows) and, at the end, a learning-curve PNG (score and curriculum difficulty over time)."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from csched.iofiles import atomic_path

from .callbacks import Callback, Record


class TrainingLog(Callback):
    """CSV with the trainer's `log_fields`; PNG of `curve_keys` against `x_key` when done."""

    def __init__(self, csv_path: str | Path, png_path: str | Path | None = None) -> None:
        self.csv_path = Path(csv_path)
        self.png_path = Path(png_path) if png_path else None
        self.rows: list[Record] = []
        self._fh: Any = None
        self._writer: csv.DictWriter | None = None

    def on_start(self, trainer: Any) -> None:
        self.fields = list(trainer.log_fields)
        self.x_key = trainer.x_key
        self.curve_keys = list(trainer.curve_keys)
        self.title = f"{trainer.algorithm} (seed {trainer.seed})"
        self.csv_path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = self.csv_path.open("w", newline="")
        self._writer = csv.DictWriter(self._fh, self.fields, extrasaction="ignore")
        self._writer.writeheader()

    def on_update(self, trainer: Any, record: Record) -> bool:
        self.rows.append(dict(record))
        if self._writer is not None:
            self._writer.writerow({k: _fmt(record.get(k)) for k in self.fields})
            self._fh.flush()
        return True

    def on_end(self, trainer: Any) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        if self.png_path is not None and self.rows:
            plot_learning_curve(self.rows, self.x_key, self.curve_keys, self.png_path, self.title)


def _fmt(value: Any) -> Any:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return "" if value is None else value


def plot_learning_curve(
    rows: list[Record], x_key: str, curve_keys: list[str], path: str | Path, title: str
) -> Path:
    """Score curves (left axis) and difficulty (right axis) against `x_key`, as a PNG."""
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
    ax.set_xlabel(x_key)
    ax.set_ylabel("score")
    ax.grid(alpha=0.3)
    if any("difficulty" in r for r in rows):
        ax2 = ax.twinx()
        ax2.plot(
            [r[x_key] for r in rows],
            [r.get("difficulty") for r in rows],
            "k:",
            lw=1,
            label="difficulty",
        )
        ax2.set_ylabel("curriculum difficulty")
        ax2.set_ylim(0, 1.05)
        ax2.legend(loc="lower right", fontsize=8)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return Path(path)
