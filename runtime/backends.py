"""Policy backends: one interface, `select(state) -> controller index`, for torch, onnxruntime and C.

A backend answers for ONE raw state (x, dx, theta, dtheta) at a time, as a 10 ms loop asks, and
applies the artifact's held selection (`csched.held_choice` with `artifact.hysteresis`): it
remembers the index it returned last and `reset()` forgets it (a new episode or run).
Backends are found by name in a small registry and imported lazily, so the C or ONNX machinery
loads only when used (and the registry itself needs no torch); add one with `register_backend`.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TypeAlias, runtime_checkable

import numpy as np

import csched as c
from csched.errors import ConfigError

if TYPE_CHECKING:
    from csched.artifact import PolicyArtifact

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
    "torch": "csched.runtime.backend_torch:TorchBackend",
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
    art = c.load_policy(artifact) if isinstance(artifact, str | Path) else artifact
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
    return getattr(importlib.import_module(module), cls)(as_artifact(artifact), **options)
