"""The scheduler network: an MLP from the 5-value observation to 3 logits (index = argmax)."""

from __future__ import annotations

import itertools
from typing import Any

import torch
from torch import nn

from .errors import ConfigError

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
        out: torch.Tensor = self.net(obs)
        return out
