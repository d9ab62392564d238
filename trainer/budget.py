"""How long a training run may go: wall time, generations or environment steps, whichever ends first."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from .errors import TrainingConfigError

_UNITS = {"s": 1.0, "m": 60.0, "h": 3600.0}


def parse_duration(text: str) -> float:
    """'90s', '10m', '1.5h' -> seconds (> 0). The unit is required: a bare '5' is refused, since
    it could as well mean minutes."""
    match = re.fullmatch(r"\s*(\d+(?:\.\d*)?)\s*([smh]?)\s*", str(text))
    if match and not match.group(2):
        number = match.group(1)
        raise TrainingConfigError(
            f"duration {text!r} has no unit: give {number}s, {number}m or {number}h "
            "(s, m or h: seconds, minutes, hours)"
        )
    if not match or float(match.group(1)) <= 0:
        raise TrainingConfigError(f"bad duration {text!r}: use e.g. 90s, 10m or 1.5h")
    return float(match.group(1)) * _UNITS[match.group(2)]


@dataclass(frozen=True)
class Budget:
    """Limits of one `learn` call; None means unlimited. At least one must be set."""

    seconds: float | None = None
    generations: int | None = None
    timesteps: int | None = None

    def __post_init__(self) -> None:
        if self.seconds is None and self.generations is None and self.timesteps is None:
            raise TrainingConfigError("a budget needs --budget, --generations or --timesteps")
        for name in ("seconds", "generations", "timesteps"):
            value = getattr(self, name)
            if value is not None and value <= 0:
                raise TrainingConfigError(f"budget {name} must be > 0, got {value}")

    def reasons(
        self, elapsed_s: float, generations: int = 0, timesteps: int = 0, unit: str = "update"
    ) -> dict[str, str]:
        """The limits reached (empty: go on), pycma-style {reason: detail}.

        The caller checks between `unit`s (a generation, an epoch ...), so the wall time can
        pass the limit by up to one of them; the detail says so when it did."""
        out: dict[str, str] = {}
        if self.seconds is not None and elapsed_s >= self.seconds:
            digits = max(1, -math.floor(math.log10(self.seconds)))  # the limit's own precision
            detail = f"{elapsed_s:.{digits}f} s >= {self.seconds:g} s"
            if round(elapsed_s, digits) > self.seconds:
                detail += (
                    f"; limits are checked between {unit}s, so the one under way at "
                    f"{self.seconds:g} s ran to its end, and the last candidate was then validated"
                )
            out["seconds"] = detail
        if self.generations is not None and generations >= self.generations:
            out["generations"] = f"{generations} >= {self.generations}"
        if self.timesteps is not None and timesteps >= self.timesteps:
            out["timesteps"] = f"{timesteps} >= {self.timesteps}"
        return out
