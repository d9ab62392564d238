"""The scheduler network: an MLP from the 5-value observation to 3 logits (index = argmax)."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import torch
from torch import nn

from .errors import ConfigError
from .observation import observe
from .params import PlantParams
from .plant import DEFAULT_PLANT
from .schedulers import HeldMemory

ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh}


class SchedulerPolicy(nn.Module):
    """MLP n_in -> hidden... -> n_out with one activation between layers, orthogonal init.

    n_out = 3 logits for an index policy; n_out = 1 for a force policy (u = f_max tanh(out)).
    """

    def __init__(
        self,
        n_in: int = 5,
        hidden: tuple[int, ...] | list[int] = (64, 64),
        n_out: int = 3,
        activation: str = "relu",
    ) -> None:
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ConfigError(
                f"unknown activation {activation!r}; choose from {', '.join(ACTIVATIONS)}"
            )
        sizes = [int(n_in), *(int(h) for h in hidden), int(n_out)]
        if any(s < 1 for s in sizes):
            raise ConfigError(f"layer sizes must be >= 1, got {sizes}")
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(itertools.pairwise(sizes)):
            layers.append(nn.Linear(a, b))
            if i < len(sizes) - 2:
                layers.append(ACTIVATIONS[activation]())
        self.net = nn.Sequential(*layers)
        self.activation = activation
        self.sizes = sizes
        self.reset_parameters()

    def reset_parameters(self, generator: torch.Generator | None = None) -> None:
        """Orthogonal weights (gain sqrt 2 for hidden layers, 0.01 for the output), zero biases."""
        linears = self.linear_layers()
        for i, layer in enumerate(linears):
            gain = 0.01 if i == len(linears) - 1 else 2.0**0.5
            nn.init.orthogonal_(layer.weight, gain=gain, generator=generator)
            nn.init.zeros_(layer.bias)

    def linear_layers(self) -> list[nn.Linear]:
        """The Linear layers in order (what the exporters walk)."""
        return [m for m in self.net if isinstance(m, nn.Linear)]

    @property
    def architecture(self) -> dict[str, Any]:
        """Everything needed to rebuild this module (stored in the artifact)."""
        return {
            "n_in": self.sizes[0],
            "hidden": self.sizes[1:-1],
            "n_out": self.sizes[-1],
            "activation": self.activation,
        }

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


class PolicyScheduler:
    """A trained `SchedulerPolicy`: observe, forward, argmax (or f_max * tanh for force policies).

    With a `hysteresis` margin > 0 the index scheduler holds (`held_choice`): it remembers the
    indices it returned last, for a batch of the same size; `reset()` starts new episodes.
    """

    def __init__(
        self,
        policy: torch.nn.Module,
        action_kind: str = "index",
        plant: PlantParams = DEFAULT_PLANT,
        name: str = "policy",
        hysteresis: float = 0.0,
    ) -> None:
        self.policy = policy.eval()
        self.action_kind = action_kind
        self.plant = plant
        self.name = name
        self.hysteresis = hysteresis
        self.memory = HeldMemory()

    def reset(self) -> None:
        """Forget the last indices: the next call starts every episode from the plain argmax."""
        self.memory.reset()

    @torch.no_grad()
    def __call__(self, states: np.ndarray) -> np.ndarray:
        out = self.policy(torch.from_numpy(observe(states, self.plant)))
        if self.action_kind == "force":
            return (self.plant.f_max * torch.tanh(out[:, 0])).double().numpy()
        if not self.hysteresis:
            return torch.argmax(out, dim=1).numpy()
        return self.memory.choose(out.numpy(), self.hysteresis)
