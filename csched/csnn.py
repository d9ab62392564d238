"""The CSNN baseline's saved form: one cost-to-go net per controller and the switch rule that picks
the controller with the lowest prediction (docs/model.md §7).

It has its own file format, `"format": "csched-csnn"` (a plain dict, torch.save, read back only
with weights_only=True), because it is three regressors, not one scheduler MLP. The trainer that
makes these files is `csched.trainer.csnn` (through `save_csnn`); evaluation reads them here
without loading it. `load_csnn` checks a file against the schema of `csched.policyfile`.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from .controllers import DEFAULT_GAINS
from .errors import ConfigError
from .initial import RADIUS_SCALE
from .limits import net_parameter_count
from .params import CONTROLLERS, ControllerGains, PlantParams, params_to_dict
from .plant import DEFAULT_PLANT, as_states
from .policyfile import (
    MAX_PARAMETERS,
    MAX_WIDTH,
    Checker,
    FileFormat,
    PolicyFile,
    content_digest,
    plain_metadata,
    read_policy_file,
    write_policy_file,
)

FORMAT_NAME = "csched-csnn"
FORMAT_VERSION = 2
"""Version 2 added `digest` and `csched_version`; version-1 files still load (docs/core.md)."""
ARCHITECTURE = {"n_in": 4, "activation": "tanh", "skip": True}
"""The fixed part of a CSNN file's `architecture`; only `hidden` (the width) varies."""
COST_DIAG = (1.0, 1.0, 5.0, 1.0)
"""State weights of the discounted cost-to-go the nets predict."""


class CostToGoNet(nn.Module):
    """4 -> 128 tanh -> 128 tanh -> 1 plus a linear skip; inputs scaled by the radius scale."""

    scale: torch.Tensor

    def __init__(self, hidden: int = 128) -> None:
        super().__init__()
        self.hidden = hidden
        self.register_buffer("scale", torch.tensor(RADIUS_SCALE, dtype=torch.float32))
        self.body = nn.Sequential(
            nn.Linear(4, hidden),
            nn.Tanh(),
            nn.Linear(hidden, hidden),
            nn.Tanh(),
            nn.Linear(hidden, 1),
        )
        self.skip = nn.Linear(4, 1)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        z = states / self.scale
        return (self.body(z) + self.skip(z))[:, 0]


class CSNNScheduler:
    """Index scheduler: argmin over the three predicted costs-to-go (ties: lowest index).

    `trainer`, `created`, `sha256` (the file's bytes) and `digest` (its contents, as for a
    policy artifact) describe the file it was loaded from (empty for a fresh one).
    """

    action_kind = "index"

    def __init__(
        self,
        nets: list[CostToGoNet],
        name: str = "csnn",
        plant: PlantParams = DEFAULT_PLANT,
        gains: ControllerGains = DEFAULT_GAINS,
        trainer: dict[str, Any] | None = None,
        sha256: str = "",
        digest: str = "",
        format_version: int = FORMAT_VERSION,
        created: str = "",
    ) -> None:
        if len(nets) != len(CONTROLLERS):
            raise ConfigError(f"CSNN needs {len(CONTROLLERS)} nets, got {len(nets)}")
        self.nets = [n.eval() for n in nets]
        self.name = name
        self.plant, self.gains = plant, gains
        self.trainer = dict(trainer or {})
        self.sha256, self.digest, self.format_version = sha256, digest, format_version
        self.created = created

    @torch.no_grad()
    def costs(self, states: np.ndarray) -> np.ndarray:
        """(N, 3) predicted discounted costs for SM, VF, LQR."""
        x = torch.as_tensor(as_states(states), dtype=torch.float32)
        return torch.stack([net(x) for net in self.nets], dim=1).double().numpy()

    def __call__(self, states: np.ndarray) -> np.ndarray:
        return np.argmin(self.costs(states), axis=1)


def net_shapes(hidden: int) -> dict[str, tuple[int, ...]]:
    """The state-dict layout of one CostToGoNet."""
    return {
        "scale": (4,),
        "body.0.weight": (hidden, 4),
        "body.0.bias": (hidden,),
        "body.2.weight": (hidden, hidden),
        "body.2.bias": (hidden,),
        "body.4.weight": (1, hidden),
        "body.4.bias": (1,),
        "skip.weight": (1, 4),
        "skip.bias": (1,),
    }


def _check_csnn(c: Checker, raw: dict[str, Any]) -> dict[str, Any]:
    """The fields of a csched-csnn file: sizes and ranges first, then the three nets' tensors."""
    c.names(raw["controllers"], "controllers", CONTROLLERS, "controller order")
    arch = c.table(raw["architecture"], "architecture", ("n_in", "hidden", "activation", "skip"))
    for key, fixed in ARCHITECTURE.items():
        if type(arch[key]) is not type(fixed) or arch[key] != fixed:
            raise c.fail(f"architecture.{key}", f"must be {fixed!r} (the CSNN net's layout)")
    hidden = c.integer(arch["hidden"], "architecture.hidden", 1)
    count = len(CONTROLLERS) * net_parameter_count(min(hidden, MAX_PARAMETERS))
    if count > MAX_PARAMETERS:
        raise c.fail(
            "architecture.hidden",
            f"width {hidden} makes {count:,} parameters, over the limit of {MAX_PARAMETERS:,}",
        )
    if hidden > MAX_WIDTH:
        raise c.fail("architecture.hidden", f"width {hidden} is over the limit of {MAX_WIDTH}")
    provenance = c.provenance(raw)
    nets = raw["nets"]
    if len(nets) != len(CONTROLLERS):
        raise c.fail("nets", f"needs one cost-to-go net per controller ({len(CONTROLLERS)})")
    states = [c.tensors(net, f"nets[{i}]", net_shapes(hidden)) for i, net in enumerate(nets)]
    for i, state in enumerate(states):
        if not bool((state["scale"] > 0).all()):
            raise c.fail(f"nets[{i}]['scale']", "must be > 0 (the nets divide states by it)")
    return {"hidden": hidden, **provenance, "nets": states}


CSNN_FILE = FileFormat(
    name=FORMAT_NAME,
    version=FORMAT_VERSION,
    label="CSNN file",
    fields={
        "controllers": (list, tuple),
        "nets": (list, tuple),
        "architecture": dict,
    },
    check=_check_csnn,
)
"""The schema of csched-csnn files (read by `csched.policyfile.read_policy_file`)."""


def csnn_from_file(pf: PolicyFile) -> CSNNScheduler:
    """Build the scheduler from a checked file: nets on the meta device, then the loaded weights."""
    f = pf.fields
    nets = []
    for state in f["nets"]:
        with torch.device("meta"):
            net = CostToGoNet(f["hidden"])
        net.load_state_dict(state, strict=True, assign=True)
        nets.append(net)
    return CSNNScheduler(
        nets,
        pf.path.stem,
        f["plant"],
        f["gains"],
        f["trainer"],
        pf.sha256,
        pf.digest,
        pf.version,
        f["created"],
    )


def load_csnn(path: str | Path) -> CSNNScheduler:
    """Read and check a csched-csnn file (weights_only=True, the schema of docs/core.md).

    Raises PolicyFileError naming the file and the field for any defect, as `load_policy` does.
    """
    return csnn_from_file(read_policy_file(path, [CSNN_FILE]))


def csnn_to_dict(
    nets: Sequence[CostToGoNet],
    trainer: dict[str, Any] | None = None,
    plant: PlantParams = DEFAULT_PLANT,
    gains: ControllerGains = DEFAULT_GAINS,
    created: str = "",
) -> dict[str, Any]:
    """The on-disk dict of a CSNN file, its `digest` included."""
    from . import __version__

    widths = {net.hidden for net in nets}
    if len(widths) != 1:
        raise ConfigError(f"the CSNN nets must share one width, got {sorted(widths)}")
    doc: dict[str, Any] = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "controllers": list(CONTROLLERS),
        "nets": [{k: v.detach().clone() for k, v in n.state_dict().items()} for n in nets],
        "architecture": {**ARCHITECTURE, "hidden": widths.pop()},
        "plant": params_to_dict(plant),
        "gains": params_to_dict(gains),
        "trainer": plain_metadata(trainer or {}),
        "created": created or dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "csched_version": __version__,
    }
    doc["digest"] = content_digest(doc)
    return doc


def save_csnn(
    path: str | Path,
    nets: Sequence[CostToGoNet],
    trainer: dict[str, Any] | None = None,
    plant: PlantParams = DEFAULT_PLANT,
    gains: ControllerGains = DEFAULT_GAINS,
    created: str = "",
) -> CSNNScheduler:
    """Write a CSNN file atomically (checked first, so it always loads back); returns it loaded.

    Raises ConfigError, before writing, when the file would be refused (NaN weights, metadata
    over the limits).
    """
    write_policy_file(path, csnn_to_dict(nets, trainer, plant, gains, created), CSNN_FILE)
    return load_csnn(path)
