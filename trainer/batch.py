"""`CartPoleBatch`: N cart-pole episodes stepped together, with curriculum resets and shaped rewards.

Both the Gymnasium envs (N = 1) and the batched SB3 VecEnv sit on this one simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import csched as c
from csched.errors import ConfigError

KINDS = ("index", "force")


@dataclass
class StepResult:
    """What one batched step returns; arrays of length N."""

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    force: np.ndarray
    index: np.ndarray
    states: np.ndarray


class CartPoleBatch:
    """N episodes; `kind="index"` takes controller indices, `kind="force"` actions in [-1, 1]."""

    def __init__(
        self,
        n: int,
        kind: str = "index",
        difficulty: float = 1.0,
        seed: int | None = None,
        plant: c.PlantParams = c.DEFAULT_PLANT,
        gains: c.ControllerGains = c.DEFAULT_GAINS,
        weights: c.RewardWeights | None = None,
    ) -> None:
        if kind not in KINDS:
            raise ConfigError(f"kind must be one of {KINDS}, got {kind!r}")
        if n < 1:
            raise ConfigError(f"need at least one env, got {n}")
        self.n, self.kind, self.plant, self.gains = n, kind, plant, gains
        self.weights = weights or (c.SCHEDULER_WEIGHTS if kind == "index" else c.FORCE_WEIGHTS)
        self.rng = np.random.default_rng(seed)
        self.difficulty = np.full(n, 1.0)
        self.set_difficulty(difficulty)
        self.states = np.zeros((n, 4))
        self.v_prev = np.full(n, np.nan)
        self.t = np.zeros(n, dtype=np.int64)

    def set_difficulty(self, difficulty: float, indices: np.ndarray | None = None) -> None:
        """Curriculum difficulty c in (0, 1] for all envs or the given ones (next reset onwards)."""
        if not 0.0 < float(difficulty) <= 1.0:
            raise ConfigError(f"difficulty must be in (0, 1], got {difficulty}")
        self.difficulty[slice(None) if indices is None else indices] = float(difficulty)

    def seed(self, seed: int | None) -> None:
        """Restart the IC generator."""
        self.rng = np.random.default_rng(seed)

    def reset(self, mask: np.ndarray | None = None, states: np.ndarray | None = None) -> np.ndarray:
        """Start new episodes where `mask` is True (all by default), from `states` or sampled ICs."""
        mask = np.ones(self.n, dtype=bool) if mask is None else mask
        k = int(mask.sum())
        if k:
            new = (
                c.as_states(states)
                if states is not None
                else c.radius_ics(k, self.difficulty[mask], self.rng)
            )
            self.states[mask] = new
            self.v_prev[mask] = np.nan
            self.t[mask] = 0
        return c.observe(self.states, self.plant)

    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every env one control period; does not reset (callers decide)."""
        s = self.states
        if self.kind == "index":
            index = np.asarray(actions, dtype=np.int64).reshape(self.n)
            if np.any((index < 0) | (index >= len(c.CONTROLLERS))):
                raise ConfigError(f"actions must be controller indices 0..{len(c.CONTROLLERS) - 1}")
            force = c.controller_force(s, index, self.gains, self.plant)
        else:
            a = np.asarray(actions, dtype=np.float64).reshape(self.n)
            force = self.plant.f_max * np.clip(a, -1.0, 1.0)
            index = np.full(self.n, -1)
        nxt = c.step(s, force, self.plant)
        reward, self.v_prev = c.shaped_reward(
            nxt,
            self.v_prev,
            self.difficulty,
            self.weights,
            index if self.kind == "index" else None,
            force,
            self.plant,
        )
        self.states = nxt
        self.t += 1
        terminated = c.failed(nxt, self.plant)
        truncated = (self.t >= self.plant.episode_steps) & ~terminated
        obs = c.observe(nxt, self.plant)
        return StepResult(obs, reward, terminated, truncated, force, index, nxt.copy())
