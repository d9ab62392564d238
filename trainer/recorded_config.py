"""Reading back the config a policy or CSNN file records (its `trainer.config`), so a shipped
model can be made again with `--config model.pt`."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .config import resolve_config
from .errors import TrainingConfigError
from .sections import TrainConfig


def records_config(trainer: Mapping[str, Any]) -> bool:
    """Whether an artifact's `trainer` field holds a resolved config (files made before configs
    were recorded hold none, or their trainer's own settings without an `algorithm`)."""
    recorded = trainer.get("config")
    return isinstance(recorded, Mapping) and "algorithm" in recorded


def config_from_artifact(trainer: Mapping[str, Any], source: str) -> TrainConfig:
    """The resolved config recorded in an artifact's `trainer` field (recorded values win over
    today's defaults, so a changed default never changes what a file says it was made with)."""
    if not records_config(trainer):
        raise TrainingConfigError(
            f"{source}: records no training config (made before configs were recorded); "
            "give the settings as flags or --config FILE.toml (configs/ holds those of "
            "csched's shipped models)"
        )
    return resolve_config(dict(trainer["config"]), source=source)


def recorded_trainer(path: str | Path) -> dict[str, Any]:
    """The `trainer` field of a policy or CSNN file (the file fully checked on the way)."""
    import csched as c
    from csched.artifact import read_torch_file
    from csched.csnn import FORMAT_NAME as CSNN_FORMAT
    from csched.csnn import load_csnn

    raw, _ = read_torch_file(path)
    if isinstance(raw, dict) and raw.get("format") == CSNN_FORMAT:
        return dict(load_csnn(path).trainer)
    return dict(c.load_policy(path).trainer)


def config_layer_from_file(path: str | Path, missing_ok: bool = False) -> dict[str, Any] | None:
    """A `--config` file: TOML, or a policy / CSNN file (.pt) whose recorded config is reused.

    With `missing_ok`, a .pt file that records no config gives None instead of an error."""
    from csched.inputs import read_toml

    path = Path(path)
    if path.suffix != ".pt":
        return read_toml(path)
    trainer = recorded_trainer(path)
    if missing_ok and not records_config(trainer):
        return None
    return config_from_artifact(trainer, str(path)).to_dict()
