"""The cart-pole plant of docs/model.md §2, vectorised over N states of shape (N, 4) = (x, dx, theta, dtheta).

`step` advances one 10 ms control period with the force held; `reference_step` is the same
scheme written for one state in plain Python, kept as the readable reference the tests compare to.
"""

from __future__ import annotations

import math

import numpy as np

from . import kernel
from .errors import InputError
from .params import PlantParams

DEFAULT_PLANT = PlantParams()


def as_states(states: np.ndarray) -> np.ndarray:
    """Check and return `states` as float64 (N, 4); a single state (4,) becomes (1, 4)."""
    arr = np.asarray(states, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise InputError(f"states must have shape (N, 4) = (x, dx, theta, dtheta), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError("states contain NaN or inf")
    return arr


def wall_force(x: np.ndarray, dx: np.ndarray, p: PlantParams = DEFAULT_PLANT) -> np.ndarray:
    """Soft-wall spring-damper force, non-zero only beyond wall_onset * x_max."""
    onset = p.wall_onset * p.x_max
    right = -p.wall_k * (x - p.x_max) - p.wall_c * np.maximum(dx, 0.0)
    left = -p.wall_k * (x + p.x_max) - p.wall_c * np.minimum(dx, 0.0)
    return np.where(x > onset, right, np.where(x < -onset, left, 0.0))


def accelerations(
    dx: np.ndarray,
    theta: np.ndarray,
    dtheta: np.ndarray,
    f_tot: np.ndarray,
    p: PlantParams = DEFAULT_PLANT,
) -> tuple[np.ndarray, np.ndarray]:
    """(ddx, ddtheta) from the equations of motion, for a total horizontal force `f_tot` on the cart."""
    inertia, m, l = p.inertia, p.m, p.l
    mass = p.M + m
    s, c = np.sin(theta), np.cos(theta)
    phi = inertia * mass - (m * l * c) ** 2
    dth2 = dtheta * dtheta
    ddx = (
        inertia * m * l * s * dth2
        - inertia * p.b * dx
        - m * m * l * l * p.g * c * s
        + m * l * p.d * c * dtheta
        + inertia * f_tot
    ) / phi
    ddth = (
        -m * m * l * l * dth2 * s * c
        + mass * m * p.g * l * s
        + m * l * p.b * dx * c
        - p.d * mass * dtheta
        - m * l * c * f_tot
    ) / phi
    return ddx, ddth


def step(
    states: np.ndarray,
    force: np.ndarray | float,
    p: PlantParams = DEFAULT_PLANT,
    f_dist: np.ndarray | float | None = None,
    accel_noise: np.ndarray | None = None,
) -> np.ndarray:
    """Advance every state one control period with `force` (clipped to ±f_max) held constant.

    `f_dist` adds an external force on the cart (N,); `accel_noise` of shape (N, substeps, 2)
    is added to (ddx, ddtheta) in each substep. Returns a new (N, 4) array.
    """
    x, dx, th, dth = (np.array(states[:, i], dtype=np.float64) for i in range(4))
    u = np.clip(np.broadcast_to(np.asarray(force, dtype=np.float64), x.shape), -p.f_max, p.f_max)
    if f_dist is not None:
        u = u + f_dist
    dt = p.dt
    for k in range(p.substeps):
        ddx, ddth = accelerations(dx, th, dth, u + wall_force(x, dx, p), p)
        if accel_noise is not None:
            ddx = ddx + accel_noise[:, k, 0]
            ddth = ddth + accel_noise[:, k, 1]
        dx = dx + ddx * dt
        x = x + dx * dt
        dth = dth + ddth * dt
        th = th + dth * dt
        np.clip(dx, -p.v_max, p.v_max, out=dx)
        np.clip(dth, -p.dtheta_max, p.dtheta_max, out=dth)
    return np.stack((x, dx, th, dth), axis=1)


def step_one(state: np.ndarray, force: float, plant: PlantParams = DEFAULT_PLANT) -> np.ndarray:
    """One control period for a single state (4,) with `force` (clipped to ±f_max) held: a new (4,).

    About a microsecond through the compiled kernel (`step` on one row: ~100 µs)."""
    if kernel.enabled():
        return kernel.step_one(state, force, plant)
    nxt: np.ndarray = step(as_states(state), float(force), plant)[0]
    return nxt


def failed(states: np.ndarray, p: PlantParams = DEFAULT_PLANT) -> np.ndarray:
    """True where the pole has fallen past theta_fail (the episode terminates)."""
    fell: np.ndarray = np.abs(states[:, 2]) > p.theta_fail
    return fell


def reference_step(
    state: tuple[float, float, float, float], force: float, p: PlantParams = DEFAULT_PLANT
) -> tuple[float, float, float, float]:
    """One control period for a single state, in scalar Python: the reference for `step`."""
    x, dx, th, dth = state
    u = min(max(force, -p.f_max), p.f_max)
    inertia, m, l, mass = p.inertia, p.m, p.l, p.M + p.m
    onset = p.wall_onset * p.x_max
    for _ in range(p.substeps):
        if x > onset:
            fw = -p.wall_k * (x - p.x_max) - p.wall_c * max(dx, 0.0)
        elif x < -onset:
            fw = -p.wall_k * (x + p.x_max) - p.wall_c * min(dx, 0.0)
        else:
            fw = 0.0
        f = u + fw
        s, c = math.sin(th), math.cos(th)
        phi = inertia * mass - (m * l * c) ** 2
        ddx = (
            inertia * m * l * s * dth**2
            - inertia * p.b * dx
            - m**2 * l**2 * p.g * c * s
            + m * l * p.d * c * dth
            + inertia * f
        ) / phi
        ddth = (
            -(m**2) * l**2 * dth**2 * s * c
            + mass * m * p.g * l * s
            + m * l * p.b * dx * c
            - p.d * mass * dth
            - m * l * c * f
        ) / phi
        dx += ddx * p.dt
        x += dx * p.dt
        dth += ddth * p.dt
        th += dth * p.dt
        dx = min(max(dx, -p.v_max), p.v_max)
        dth = min(max(dth, -p.dtheta_max), p.dtheta_max)
    return (x, dx, th, dth)
