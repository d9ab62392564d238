"""The torch backend: the artifact's own layers, the reference the C and ONNX backends match."""

from __future__ import annotations

import numpy as np
import torch

import csched as c
from csched.artifact import PolicyArtifact

from .backends import HeldBackend, StateLike, held_index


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
