"""The network as plain float32 arrays, its int8 quantisation, and a numpy forward that emulates
the generated C (float or int8); `csched.export.model` builds them once per export."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from csched.errors import ConfigError
from csched.initial import box_ics
from csched.observation import observe

from .numerics import dense32

if TYPE_CHECKING:  # the policy file's class: torch, which running a bundle needs not
    from csched.artifact import PolicyArtifact

INT8_MAX = 127
CALIBRATION_N = 20_000
CALIBRATION_SEED = 11


@dataclass(frozen=True)
class Dense:
    """One layer y = W x + b; `weight` is (out, in) like torch; `qweight`/`scale` when quantised
    (then `bias` is the bias-corrected one that the int8 C and ONNX use)."""

    weight: np.ndarray
    bias: np.ndarray
    qweight: np.ndarray | None = None
    scale: np.ndarray | None = None

    @property
    def int8(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(qweight, scale) when the layer is quantised, else None."""
        if self.qweight is None or self.scale is None:
            return None
        return self.qweight, self.scale

    @property
    def n_in(self) -> int:
        return int(self.weight.shape[1])

    @property
    def n_out(self) -> int:
        return int(self.weight.shape[0])


def dense_layers(artifact: PolicyArtifact, int8: bool = False) -> list[Dense]:
    """The artifact's Linear layers as float32 arrays; checks them.

    With `int8` the hidden layers are quantised and each of their biases absorbs the layer's
    mean quantisation error on calibration states (bias correction, see `calibrated`). An export
    builds them once, through `csched.export.model.ExportModel`.
    """
    layers = float_layers(artifact)
    return calibrated(layers, artifact) if int8 else layers


def float_layers(artifact: PolicyArtifact) -> list[Dense]:
    """The artifact's Linear layers as float32 arrays; ConfigError for NaN/inf or a wrong input."""
    layers = []
    for k, lin in enumerate(artifact.policy.linear_layers()):
        w = lin.weight.detach().cpu().numpy().astype(np.float32)
        b = lin.bias.detach().cpu().numpy().astype(np.float32)
        if not (np.isfinite(w).all() and np.isfinite(b).all()):
            raise ConfigError(f"layer {k} of the policy holds NaN or inf weights; nothing exported")
        layers.append(Dense(w, b))
    if layers[0].n_in != 5:
        raise ConfigError(f"the network takes {layers[0].n_in} inputs; csched exports need 5")
    return layers


def calibrated(layers: list[Dense], artifact: PolicyArtifact) -> list[Dense]:
    """The int8 layers of `layers`: the int8 calibration (bias correction on calibration states)."""
    calibration = observe(calibration_states(), artifact.plant)
    return bias_corrected(layers, artifact.policy.activation, calibration)


def calibration_states(n: int = CALIBRATION_N, seed: int = CALIBRATION_SEED) -> np.ndarray:
    """States uniform in the benchmark box (a seed disjoint from verification's) for int8."""
    return box_ics(n, seed)


def bias_corrected(layers: list[Dense], activation: str, obs: np.ndarray) -> list[Dense]:
    """Quantise the hidden layers; shift each bias by E[(W - s q) h] over the float activations h.

    Rounding errors of a row do not average out over one input distribution; this removes their
    mean (bias correction, Nagel et al. 2019). The output layer stays float32: it holds few
    weights (3 x 64) but decides the argmax, and near-tied Q-values (DQN) flip under int8.
    """
    h = obs.astype(np.float64)
    out = []
    for k, layer in enumerate(layers):
        if k == len(layers) - 1:
            out.append(layer)
            break
        qweight, scale = _quantised(layer.weight)
        error = (layer.weight - qweight * scale[:, None]).astype(np.float64) @ h.mean(axis=0)
        out.append(Dense(layer.weight, (layer.bias + error).astype(np.float32), qweight, scale))
        h = h @ layer.weight.T.astype(np.float64) + layer.bias
        if k < len(layers) - 1:
            h = np.maximum(h, 0.0) if activation == "relu" else np.tanh(h)
    return out


def quantise(weight: np.ndarray, bias: np.ndarray) -> Dense:
    """Symmetric per-output-channel int8: q = round(w / s), s = max|w_row| / 127 (1 for a zero row)."""
    qweight, scale = _quantised(weight)
    return Dense(weight, bias, qweight, scale)


def _quantised(weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q int8, s float32) with q = round(w / s) per row, s = max|w_row| / 127."""
    peak = np.abs(weight).max(axis=1)
    scale = np.where(peak > 0, peak / INT8_MAX, 1.0).astype(np.float32)
    return np.clip(np.rint(weight / scale[:, None]), -INT8_MAX, INT8_MAX).astype(np.int8), scale


def forward(
    layers: list[Dense], obs: np.ndarray, activation: str, int8: bool = False, fused: bool = False
) -> np.ndarray:
    """float32 forward pass as the C computes it: int8 accumulates sum(q x) in float, then * s + b;
    a float layer sums in the C's order, fused (`P_FUSED` 1) or not (`numerics.dense32`)."""
    h = np.asarray(obs, dtype=np.float32)
    for k, layer in enumerate(layers):
        quant = layer.int8 if int8 else None
        if quant is not None:
            h = (h @ quant[0].T.astype(np.float32)) * quant[1] + layer.bias
        else:
            h = dense32(h, layer.weight, layer.bias, fused)
        if k < len(layers) - 1:
            h = np.maximum(h, np.float32(0)) if activation == "relu" else np.tanh(h)
    return h.astype(np.float32)


def source_sha256(artifact: PolicyArtifact) -> str:
    """The policy file's sha256, or (for an unsaved artifact) a hash of its weights."""
    if artifact.sha256:
        return artifact.sha256
    h = hashlib.sha256()
    for lin in artifact.policy.linear_layers():
        h.update(lin.weight.detach().cpu().numpy().astype(np.float32).tobytes())
        h.update(lin.bias.detach().cpu().numpy().astype(np.float32).tobytes())
    return h.hexdigest()
