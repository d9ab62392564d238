"""Policy backends: one interface, `select(state) -> controller index`, for torch, onnxruntime and C.

A backend answers for ONE raw state (x, dx, theta, dtheta) at a time, as a 10 ms loop asks, and
applies the artifact's held selection (`csched.held_choice` with `artifact.hysteresis`): it
remembers the index it returned last and `reset()` forgets it (a new episode or run).
Backends are found by name in a small registry and imported lazily, so the C or ONNX machinery
loads only when used; add one with `register_backend`.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol, TypeAlias, runtime_checkable

import numpy as np
import torch

import csched as c
from csched.artifact import PolicyArtifact
from csched.errors import ConfigError

StateLike: TypeAlias = Sequence[float] | np.ndarray
"""One raw state (x, dx, theta, dtheta): any 4-sequence of floats or a (4,) array."""


@runtime_checkable
class Backend(Protocol):
    """Picks a controller index for one raw state; `name` labels reports. With a hysteresis
    margin the answer depends on the index returned last, which `reset()` forgets."""

    name: str

    def select(self, state: StateLike) -> int:
        """Controller index (0 SM, 1 VF, 2 LQR) for the state (x, dx, theta, dtheta)."""
        ...

    def reset(self) -> None:
        """Forget the index returned last: the next `select` is the plain argmax."""
        ...


class HeldBackend:
    """The memory of a backend that holds: the artifact's margin and the index it returned last
    (`c.NO_INDEX` at first and after `reset()`)."""

    def __init__(self, artifact: PolicyArtifact) -> None:
        self.margin = artifact.hysteresis
        self.previous = c.NO_INDEX

    def reset(self) -> None:
        self.previous = c.NO_INDEX


def held_index(logits: np.ndarray, previous: int, margin: float) -> int:
    """`csched.held_choice` for one state: logits (1, 3) and the index returned last."""
    return int(c.held_choice(logits, np.array((previous,)), margin)[0])


_REGISTRY: dict[str, str] = {
    "torch": "csched.runtime.backends:TorchBackend",
    "onnx": "csched.runtime.backend_onnx:OnnxBackend",
    "c": "csched.runtime.backend_c:CBackend",
}


def register_backend(name: str, target: str) -> None:
    """Register a backend class as "module:Class"; it is built as `Class(artifact, **options)`."""
    _REGISTRY[name] = target


def backend_names() -> list[str]:
    """Registered backend names."""
    return sorted(_REGISTRY)


def as_artifact(artifact: PolicyArtifact | str | Path) -> PolicyArtifact:
    """An index-policy artifact, loading a path with `c.load_policy` (raises PolicyFileError)."""
    art = artifact if isinstance(artifact, PolicyArtifact) else c.load_policy(artifact)
    if art.action_kind != "index":
        raise ConfigError(
            f"{art.name}: the runtime runs index schedulers (action_kind 'index'); "
            f"this policy outputs a {art.action_kind!r}"
        )
    return art


def make_backend(name: str, artifact: PolicyArtifact | str | Path, **options: Any) -> Backend:
    """Build backend `name` ("torch", "onnx", "c") for a policy artifact or policy file path.

    Options go to the backend (e.g. `work_dir` for the C and ONNX builds). Raises ConfigError
    for an unknown name or a force policy, PolicyFileError for a bad file.
    """
    if name not in _REGISTRY:
        raise ConfigError(f"unknown backend {name!r}; choose from {', '.join(backend_names())}")
    module, cls = _REGISTRY[name].split(":")
    backend: Backend = getattr(importlib.import_module(module), cls)(
        as_artifact(artifact), **options
    )
    return backend


class TorchBackend(HeldBackend):
    """The artifact's torch layers, single-threaded, under inference mode.

    The layers' `forward` is called in sequence, skipping `nn.Module.__call__` and its hook
    machinery, which costs more than the 5-64-64-3 arithmetic itself (about half a call).
    """

    name = "torch"

    def __init__(self, artifact: PolicyArtifact, threads: int | None = 1) -> None:
        """`threads` sets torch's (process-wide) intra-op thread count; None leaves it."""
        if threads is not None:
            torch.set_num_threads(threads)
        self.policy = artifact.policy.eval()
        self.layers = list(self.policy.net)
        self.plant = artifact.plant
        super().__init__(artifact)

    def select(self, state: StateLike) -> int:
        obs = c.observe(np.asarray(state, dtype=np.float64).reshape(1, 4), self.plant)
        with torch.inference_mode():
            h = torch.from_numpy(obs)
            for layer in self.layers:
                h = layer.forward(h)
            if self.margin:
                self.previous = held_index(h.numpy(), self.previous, self.margin)
            else:  # the plain argmax, as fast as before
                self.previous = int(torch.argmax(h, dim=1))
            return self.previous
