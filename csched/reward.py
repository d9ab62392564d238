"""Mode-preference scores and the shaped rewards of docs/model.md §5, vectorised over states (N, 4)."""

from __future__ import annotations

import math

import numpy as np

from .params import SCHEDULER_WEIGHTS, PlantParams, PreferenceParams, RewardWeights
from .plant import DEFAULT_PLANT

DEFAULT_PREFERENCE = PreferenceParams()


def _sigmoid(z: np.ndarray) -> np.ndarray:
    out: np.ndarray = 1.0 / (1.0 + np.exp(-z))
    return out


def preference_scores(
    states: np.ndarray, p: PlantParams = DEFAULT_PLANT, pref: PreferenceParams = DEFAULT_PREFERENCE
) -> np.ndarray:
    """(N, 3) scores for (SM, VF, LQR): how suited each controller is to each state."""
    e_th = np.abs(states[:, 2]) / pref.theta_ref
    e_x = np.abs(states[:, 0]) / p.x_max
    e_v = np.clip(
        np.sqrt((states[:, 1] / p.v_max) ** 2 + (states[:, 3] / p.dtheta_max) ** 2)
        / pref.energy_ref,
        0.0,
        1.0,
    )
    tilt = e_th + pref.mu_x * e_x
    k = pref.slope
    s_sm = _sigmoid(k * tilt - pref.sm_offset)
    s_vf = _sigmoid(k * (e_v - pref.kappa * e_th) - pref.vf_offset)
    s_lqr = _sigmoid(k * (1.0 - tilt) - pref.lqr_offset) * (np.maximum(0.0, 1.0 - e_v) + 1e-8) ** 2
    return np.stack((s_sm, s_vf, s_lqr), axis=1)


def preference_probs(scores: np.ndarray, pref: PreferenceParams = DEFAULT_PREFERENCE) -> np.ndarray:
    """q = softmax(scores / temperature), row-wise."""
    z = scores / pref.temperature
    z = np.exp(z - z.max(axis=1, keepdims=True))
    probs: np.ndarray = z / z.sum(axis=1, keepdims=True)
    return probs


def lyapunov(states: np.ndarray, w: RewardWeights = SCHEDULER_WEIGHTS) -> np.ndarray:
    """V = s^T diag(v_diag) s."""
    v: np.ndarray = (states**2) @ np.asarray(w.v_diag)
    return v


def _gauss(v: np.ndarray, half_width: float) -> np.ndarray:
    sigma = half_width / math.sqrt(2.0 * math.log(2.0))
    return np.exp(-0.5 * (v / sigma) ** 2)


def shaped_reward(
    states: np.ndarray,
    v_prev: np.ndarray | None,
    difficulty: np.ndarray | float,
    w: RewardWeights = SCHEDULER_WEIGHTS,
    index: np.ndarray | None = None,
    force: np.ndarray | None = None,
    p: PlantParams = DEFAULT_PLANT,
    pref: PreferenceParams = DEFAULT_PREFERENCE,
) -> tuple[np.ndarray, np.ndarray]:
    """Reward of one control step and the new V, for `states` after the step.

    `v_prev` is V after the previous step; None, or NaN entries, mark an episode's first step,
    where docs/model.md sets V_prev = V (no progress term).
    `index` adds the mode-preference term (when w.pref != 0); `force` the force penalty.
    All weights are scaled by the curriculum `difficulty`.
    """
    v = lyapunov(states, w)
    v_prev = v if v_prev is None else np.where(np.isnan(v_prev), v, v_prev)
    h_x = _gauss(states[:, 0], w.center_width)
    h_th = _gauss(states[:, 2], w.theta_width)
    r = (
        w.alive
        - w.states * v
        + w.prog * (v_prev - v)
        + w.center * h_x
        + w.theta * h_th
        + w.origin * h_x * h_th
    )
    if index is not None and w.pref:
        q = preference_probs(preference_scores(states, p, pref), pref)
        q_i = np.take_along_axis(q, np.asarray(index, dtype=np.int64)[:, None], axis=1)[:, 0]
        r = r + w.pref * (np.log(q_i + pref.eps) + pref.shift)
    if force is not None and w.force:
        r = r - w.force * np.asarray(force) ** 2
    return np.asarray(difficulty) * r, v
