"""The policy artifact `policy.pt`: a plain dict saved with torch.save, loaded with weights_only=True.

Every trainer writes one; eval, export, runtime and SIL read it. `load_policy` validates it and
names the file in every error, so a foreign, truncated or tampered file never gets further.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import io
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from .controllers import DEFAULT_GAINS
from .errors import ConfigError, PolicyFileError
from .iofiles import atomic_write_bytes
from .observation import OBS_MAP_ID, observation_spec
from .params import (
    CONTROLLERS,
    ControllerGains,
    PlantParams,
    params_from_dict,
    params_to_dict,
)
from .plant import DEFAULT_PLANT
from .policy import SchedulerPolicy
from .schedulers import PolicyScheduler

FORMAT_NAME = "csched-policy"
FORMAT_VERSION = 1
ACTION_KINDS = {"index": len(CONTROLLERS), "force": 1}
"""Action kind -> the number of network outputs it implies."""


def _version() -> str:
    from . import __version__

    return __version__


@dataclass
class PolicyArtifact:
    """A scheduler policy with everything needed to run, evaluate and export it."""

    policy: SchedulerPolicy
    action_kind: str = "index"
    plant: PlantParams = DEFAULT_PLANT
    gains: ControllerGains = DEFAULT_GAINS
    trainer: dict[str, Any] = field(default_factory=dict)
    created: str = ""
    csched_version: str = ""
    path: Path | None = None
    sha256: str = ""

    def __post_init__(self) -> None:
        if self.action_kind not in ACTION_KINDS:
            raise ConfigError(f"action_kind must be one of {sorted(ACTION_KINDS)}")
        if self.policy.sizes[-1] != ACTION_KINDS[self.action_kind]:
            raise ConfigError(
                f"a {self.action_kind!r} policy needs {ACTION_KINDS[self.action_kind]} outputs, "
                f"the network has {self.policy.sizes[-1]}"
            )

    @property
    def name(self) -> str:
        """A short label for reports: the file stem, else the training algorithm."""
        return self.path.stem if self.path else str(self.trainer.get("algorithm", "policy"))

    def scheduler(self) -> PolicyScheduler:
        """This policy as a vectorised scheduler for `rollout`."""
        return PolicyScheduler(self.policy, self.action_kind, self.plant, self.name)

    def to_dict(self) -> dict[str, Any]:
        """The on-disk dict (plain types and tensors only)."""
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "architecture": self.policy.architecture,
            "state_dict": {k: v.detach().clone() for k, v in self.policy.state_dict().items()},
            "observation": observation_spec(self.plant),
            "controllers": list(CONTROLLERS),
            "action_kind": self.action_kind,
            "plant": params_to_dict(self.plant),
            "gains": params_to_dict(self.gains),
            "trainer": self.trainer,
            "created": self.created or _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "csched_version": self.csched_version or _version(),
        }

    def save(self, path: str | Path) -> Path:
        """Write the artifact atomically; returns the path and sets `sha256`."""
        buf = io.BytesIO()
        torch.save(self.to_dict(), buf)
        data = buf.getvalue()
        atomic_write_bytes(path, data)
        self.path = Path(path)
        self.sha256 = hashlib.sha256(data).hexdigest()
        return self.path


def save_policy(
    path: str | Path,
    policy: SchedulerPolicy,
    action_kind: str = "index",
    trainer: dict[str, Any] | None = None,
    plant: PlantParams = DEFAULT_PLANT,
    gains: ControllerGains = DEFAULT_GAINS,
) -> PolicyArtifact:
    """Wrap `policy` in an artifact and save it; `trainer` says who trained it and how."""
    art = PolicyArtifact(policy, action_kind, plant, gains, dict(trainer or {}))
    art.save(path)
    return art


def _require(cond: bool, path: Path, reason: str) -> None:
    if not cond:
        raise PolicyFileError(path, reason)


def read_torch_file(path: str | Path) -> tuple[Any, bytes]:
    """Load any torch file with weights_only=True; returns (object, file bytes) for hashing.

    Raises PolicyFileError for a missing or unreadable file, junk bytes, or a pickle whose
    loading could run code.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise PolicyFileError(path, "no such file") from None
    except OSError as exc:
        raise PolicyFileError(path, f"cannot read ({exc.strerror})") from None
    try:
        return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True), data
    except pickle.UnpicklingError as exc:
        if "GLOBAL" not in str(exc):  # junk bytes also surface as UnpicklingError
            raise PolicyFileError(
                path, "not a readable torch file (corrupt or another format)"
            ) from None
        raise PolicyFileError(
            path,
            "refused: it holds Python objects beyond tensors and plain data, and loading it "
            "could run code (a csched policy never does)",
        ) from None
    except Exception:
        raise PolicyFileError(
            path, "not a readable torch file (truncated, corrupt, or another format)"
        ) from None


def load_policy(path: str | Path) -> PolicyArtifact:
    """Read and validate a policy file.

    Raises PolicyFileError for a missing or unreadable file, a file that is not a csched policy,
    a newer format version, a code-carrying pickle, mismatched shapes or NaN/inf weights.
    """
    path = Path(path)
    raw, data = read_torch_file(path)
    _require(isinstance(raw, dict), path, "not a csched policy (the file holds no dict)")
    _require(
        raw.get("format") == FORMAT_NAME,
        path,
        f"not a csched policy (format {raw.get('format')!r}, expected {FORMAT_NAME!r})",
    )
    version = raw.get("version")
    _require(isinstance(version, int), path, "no integer format version")
    _require(
        version <= FORMAT_VERSION,
        path,
        f"format version {version} is newer than this csched reads ({FORMAT_VERSION}); "
        "upgrade csched",
    )
    missing = {"architecture", "state_dict", "action_kind", "controllers", "observation"} - set(raw)
    _require(not missing, path, f"missing field(s): {', '.join(sorted(missing))}")
    _require(
        list(raw["controllers"]) == list(CONTROLLERS),
        path,
        f"controller order {raw['controllers']} differs from {list(CONTROLLERS)}",
    )
    obs_id = raw["observation"].get("id") if isinstance(raw["observation"], dict) else None
    _require(obs_id == OBS_MAP_ID, path, f"unknown observation map {obs_id!r}")
    arch = raw["architecture"]
    try:
        policy = SchedulerPolicy(
            arch["n_in"], tuple(arch["hidden"]), arch["n_out"], arch["activation"]
        )
    except (KeyError, TypeError, ConfigError) as exc:
        raise PolicyFileError(path, f"bad architecture {arch!r}: {exc}") from None
    _require(policy.sizes[0] == 5, path, f"the network takes {policy.sizes[0]} inputs, not 5")
    state = raw["state_dict"]
    _require(isinstance(state, dict), path, "state_dict is not a dict")
    for key, tensor in state.items():
        _require(isinstance(tensor, torch.Tensor), path, f"state_dict[{key!r}] is not a tensor")
        _require(bool(torch.isfinite(tensor).all()), path, f"weights {key!r} contain NaN or inf")
    try:
        policy.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = str(exc).splitlines()[1].strip() if "\n" in str(exc) else str(exc)
        raise PolicyFileError(path, f"weights do not match the architecture: {first}") from None
    try:
        plant = params_from_dict(PlantParams, raw.get("plant", {}))
        gains = params_from_dict(ControllerGains, raw.get("gains", {}))
        art = PolicyArtifact(
            policy.eval(),
            raw["action_kind"],
            plant,
            gains,
            dict(raw.get("trainer", {})),
            str(raw.get("created", "")),
            str(raw.get("csched_version", "")),
            path,
            hashlib.sha256(data).hexdigest(),
        )
    except (ConfigError, TypeError) as exc:
        raise PolicyFileError(path, str(exc)) from None
    return art
