"""Progress bars: tqdm on standard error, drawn only when standard error is a terminal.

Every csched progress bar comes from `progress_bar`, so a log file or a pipe never receives
tqdm's carriage-return frames (which glue the lines of a log together); `enabled=False` turns a
bar off for `-q` / `--no-progress`.
"""

from __future__ import annotations

import sys
from typing import Any

from tqdm import tqdm


def progress_bar(
    total: float | None, desc: str, unit: str, enabled: bool = True, **options: Any
) -> tqdm:
    """A tqdm bar on stderr; off when `enabled` is False or stderr is not a terminal."""
    return tqdm(
        total=total,
        desc=desc,
        unit=unit,
        file=sys.stderr,
        disable=True if not enabled else None,
        **options,
    )
