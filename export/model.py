"""The network an export writes, built once: every writer (header, ONNX, reference, emulation)
takes one `ExportModel`, so an export checks the weights once and calibrates int8 at most once."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from csched.observation import observe
from csched.schedulers import HeldMemory

from . import weights
from .weights import Dense, forward

if TYPE_CHECKING:  # the policy file's class: torch, which running a bundle needs not
    from csched.artifact import PolicyArtifact


class ExportModel:
    """An artifact's layers as float32 arrays (checked on construction) and, on first use, its
    int8 layers (the calibration runs once per model); `sha256` names the source policy."""

    def __init__(self, artifact: PolicyArtifact) -> None:
        self.artifact = artifact
        self.float_layers = weights.float_layers(artifact)
        self.sha256 = weights.source_sha256(artifact)
        self._int8_layers: list[Dense] | None = None

    def layers(self, int8: bool = False) -> list[Dense]:
        """The float layers, or the int8 ones (calibrated here the first time they are asked for)."""
        if not int8:
            return self.float_layers
        if self._int8_layers is None:
            self._int8_layers = weights.calibrated(self.float_layers, self.artifact)
        return self._int8_layers


def as_model(source: PolicyArtifact | ExportModel) -> ExportModel:
    """`source` itself when it is a model, else a new model of the artifact."""
    return source if isinstance(source, ExportModel) else ExportModel(source)


class NumpyScheduler:
    """A scheduler running the numpy emulation of the exported net (int8 or float; `fused` as a
    build with `P_FUSED` 1 computes it) for `rollout`;
    it holds with the artifact's margin (`held_choice`) as the header does; `reset()` forgets."""

    def __init__(
        self, source: PolicyArtifact | ExportModel, int8: bool = True, fused: bool = False
    ) -> None:
        model = as_model(source)
        artifact = model.artifact
        self.layers = model.layers(int8)
        self.int8 = int8
        self.fused = fused
        self.activation = artifact.policy.activation
        self.action_kind = artifact.action_kind
        self.plant = artifact.plant
        self.name = f"{artifact.name}-{'int8' if int8 else 'float'}"
        self.hysteresis = artifact.hysteresis
        self.memory = HeldMemory()

    def reset(self) -> None:
        self.memory.reset()

    def logits(self, states: np.ndarray) -> np.ndarray:
        """Network outputs (N, n_out) for states (N, 4)."""
        obs = observe(states, self.plant)
        return forward(self.layers, obs, self.activation, self.int8, self.fused)

    def __call__(self, states: np.ndarray) -> np.ndarray:
        out = self.logits(states)
        if self.action_kind == "force":
            return self.plant.f_max * np.tanh(out[:, 0].astype(np.float64))
        if not self.hysteresis:
            return np.argmax(out, axis=1)
        return self.memory.choose(out, self.hysteresis)
