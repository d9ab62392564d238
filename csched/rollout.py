"""Closed-loop simulation of many episodes at once: scheduler -> controller -> plant, 100 Hz."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .controllers import DEFAULT_GAINS, controller_force
from .params import ControllerGains, PlantParams, RewardWeights
from .plant import DEFAULT_PLANT, as_states, failed, step
from .reward import shaped_reward
from .schedulers import Scheduler


@dataclass
class Trajectory:
    """Recorded episodes. After a failure an episode is frozen: its later rows repeat the last state.

    states (N, K+1, 4) from s_0; indices (N, K) (-1 for force policies); forces (N, K);
    length (N,) control steps run (the failing step included); failed (N,); returns (N,)
    the shaped-reward return when weights were given, else None.
    """

    states: np.ndarray
    indices: np.ndarray
    forces: np.ndarray
    length: np.ndarray
    failed: np.ndarray
    returns: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.states.shape[0])

    def active_mask(self) -> np.ndarray:
        """(N, K) True for the steps each episode actually ran."""
        return np.arange(self.indices.shape[1])[None, :] < self.length[:, None]


def rollout(
    ics: np.ndarray,
    scheduler: Scheduler,
    steps: int | None = None,
    plant: PlantParams = DEFAULT_PLANT,
    gains: ControllerGains = DEFAULT_GAINS,
    f_dist: np.ndarray | None = None,
    accel_noise: np.ndarray | None = None,
    weights: RewardWeights | None = None,
    difficulty: float = 1.0,
) -> Trajectory:
    """Run every IC for `steps` control periods (default: the plant's 5 s episode).

    `f_dist` (N, steps) is an external force per period, `accel_noise` (N, steps, substeps, 2)
    additive accelerations; `weights` also accumulates the shaped reward at `difficulty`.
    """
    s = as_states(ics).copy()
    n = s.shape[0]
    k_max = plant.episode_steps if steps is None else steps
    states = np.empty((n, k_max + 1, 4))
    states[:, 0] = s
    indices = np.full((n, k_max), -1, dtype=np.int8)
    forces = np.zeros((n, k_max))
    alive = ~failed(s, plant)
    length = np.zeros(n, dtype=np.int64)
    returns = np.zeros(n) if weights is not None else None
    v_prev = np.full(n, np.nan)
    force_policy = getattr(scheduler, "action_kind", "index") == "force"
    for k in range(k_max):
        out = np.asarray(scheduler(s))
        if force_policy:
            u = np.clip(out.astype(np.float64), -plant.f_max, plant.f_max)
            idx = None
        else:
            idx = out.astype(np.int64)
            u = controller_force(s, idx, gains, plant)
            indices[:, k] = np.where(alive, idx, -1)
        nxt = step(
            s,
            u,
            plant,
            None if f_dist is None else f_dist[:, k],
            None if accel_noise is None else accel_noise[:, k],
        )
        forces[:, k] = np.where(alive, u, 0.0)
        if weights is not None and returns is not None:
            r, v_prev = shaped_reward(nxt, v_prev, difficulty, weights, idx, u, plant)
            returns += np.where(alive, r, 0.0)
        s = np.where(alive[:, None], nxt, s)
        states[:, k + 1] = s
        length += alive
        alive &= ~failed(s, plant)
        if not alive.any():
            states[:, k + 2 :] = s[:, None]
            break
    return Trajectory(states, indices, forces, length, ~alive, returns)
