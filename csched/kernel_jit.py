"""The compiled closed-loop step (numba `@njit(cache=True)`, no fastmath): plant substeps,
the three controllers, the shaped reward and the benchmark stage cost.

Every expression is written operation for operation in the order the numpy reference
evaluates it (`plant.step`, `controllers.all_forces`, `reward.shaped_reward`, the oracle's
stage cost), so the plant and controllers match it bit for bit; only exp/log in the reward
can differ by one ulp (numpy has its own SIMD exp/log, the kernel calls libm). 4-term dot
products are summed as (s0 k0 + s2 k2) + (s1 k1 + s3 k3), the order OpenBLAS' dgemv gives
numpy's `states @ k` here. Rows run in blocks of BLOCK, structure of arrays: the libm sin/cos
calls of a substep go in one loop, the arithmetic in another that has no calls.

Parameters arrive packed in float64 vectors (`plant_vector`, ...): the layout constants live in
this file because numba freezes globals into the cached machine code and re-validates that
cache against this file only.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .params import ControllerGains, CostParams, PlantParams, PreferenceParams, RewardWeights

BLOCK = 64
"""Rows advanced together: small enough to stay in L1, large enough to hide the sin/cos latency."""

# plant vector
(P_M, P_MP, P_L, P_B, P_D, P_G, P_FMAX, P_VMAX, P_DTHMAX, P_XMAX) = range(10)
(P_WK, P_WC, P_ONSET, P_FAIL, P_DT, P_SUB, P_INERTIA, P_MASS) = range(10, 18)
# gains vector: lqr[0:4], vf[4:8], then the sliding-mode parameters
G_LQR, G_VF, G_LAM, G_PHI, G_GAM = 0, 4, 8, 9, 10
# reward vector: weights, the Lyapunov diagonal [8:12], Gaussian sigmas, preference parameters
(W_ALIVE, W_STATES, W_PROG, W_CENTER, W_THETA, W_ORIGIN, W_PREF, W_FORCE, W_V) = range(9)
(W_SIGX, W_SIGTH, W_THREF, W_EREF, W_KAPPA, W_MUX, W_SLOPE) = range(12, 19)
(W_SMOFF, W_VFOFF, W_LQROFF, W_TEMP, W_SHIFT, W_EPS) = range(19, 25)
# cost vector: p_diag[0:4], r, T
C_P, C_R, C_T = 0, 4, 5


P_SIZE, G_SIZE, W_SIZE, C_SIZE = 18, 11, 25, 6


def _vector(values: list[float], size: int) -> np.ndarray:
    vec = np.array(values, dtype=np.float64)
    if vec.shape != (size,):
        raise AssertionError(f"{vec.size} kernel parameters where the layout has {size}")
    return vec


def plant_vector(p: PlantParams) -> np.ndarray:
    """PlantParams packed for the kernel (derived constants computed as the numpy code does)."""
    return _vector(
        [
            *(p.M, p.m, p.l, p.b, p.d, p.g, p.f_max, p.v_max, p.dtheta_max, p.x_max),
            *(p.wall_k, p.wall_c, p.wall_onset * p.x_max, p.theta_fail, p.dt, p.substeps),
            *(p.inertia, p.M + p.m),
        ],
        P_SIZE,
    )


def gains_vector(g: ControllerGains) -> np.ndarray:
    """ControllerGains packed for the kernel."""
    return _vector([*g.lqr, *g.vf, g.sm_lambda, g.sm_phi, g.sm_gamma], G_SIZE)


def reward_vector(w: RewardWeights, pref: PreferenceParams) -> np.ndarray:
    """RewardWeights and PreferenceParams packed for the kernel (sigmas as `reward._gauss`)."""
    scale = math.sqrt(2.0 * math.log(2.0))
    return _vector(
        [
            *(w.alive, w.states, w.prog, w.center, w.theta, w.origin, w.pref, w.force, *w.v_diag),
            *(w.center_width / scale, w.theta_width / scale),
            *(pref.theta_ref, pref.energy_ref, pref.kappa, pref.mu_x, pref.slope),
            *(pref.sm_offset, pref.vf_offset, pref.lqr_offset, pref.temperature, pref.shift),
            pref.eps,
        ],
        W_SIZE,
    )


def cost_vector(cost: CostParams) -> np.ndarray:
    """CostParams' stage-cost terms packed for the kernel."""
    return _vector([*cost.p_diag, cost.r, cost.T], C_SIZE)


# -- scalar pieces ----------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _clip(v: float, lo: float, hi: float) -> float:
    """np.clip for one value (NaN passes through, as in numpy)."""
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@njit(cache=True, error_model="numpy")
def _dot4(a: float, b: float, c: float, d: float, k: np.ndarray, o: int) -> float:
    """(a, b, c, d) . k[o:o+4] in numpy's summation order."""
    dot: float = (a * k[o] + c * k[o + 2]) + (b * k[o + 1] + d * k[o + 3])
    return dot


@njit(cache=True, error_model="numpy")
def _force(
    idx: int,
    x: float,
    dx: float,
    th: float,
    dth: float,
    sn: float,
    cs: float,
    gains: np.ndarray,
    plant: np.ndarray,
) -> float:
    """controllers.controller_force for one state (sn, cs = sin, cos of th): clipped, 0 off 0..2."""
    if idx == 0:
        m, l = plant[P_MP], plant[P_L]
        dth_r = -gains[G_LAM] * dth
        ddx_r = 0.0
        if not abs(cs) < 1e-3:
            ddx_r = (-plant[P_INERTIA] * dth_r + m * plant[P_G] * l * sn) / (m * l * cs)
        u_hat = (
            (plant[P_M] + m) * ddx_r + m * l * cs * dth_r - m * l * sn * dth * dth + plant[P_B] * dx
        )
        sigma = dth + gains[G_LAM] * th
        f = u_hat + gains[G_GAM] * _clip(sigma / gains[G_PHI], -1.0, 1.0)
    elif idx == 1:
        f = -_dot4(x, dx, th, dth, gains, G_VF)
    elif idx == 2:
        f = -_dot4(x, dx, th, dth, gains, G_LQR)
    else:
        return 0.0
    return _clip(f, -plant[P_FMAX], plant[P_FMAX])


@njit(cache=True, error_model="numpy")
def _scores(
    x: float, dx: float, th: float, dth: float, w: np.ndarray, plant: np.ndarray
) -> tuple[float, float, float]:
    """reward.preference_scores for one state: (SM, VF, LQR)."""
    e_th = abs(th) / w[W_THREF]
    e_x = abs(x) / plant[P_XMAX]
    a = dx / plant[P_VMAX]
    b = dth / plant[P_DTHMAX]
    e_v = _clip(math.sqrt(a * a + b * b) / w[W_EREF], 0.0, 1.0)
    tilt = e_th + w[W_MUX] * e_x
    k = w[W_SLOPE]
    s_sm = 1.0 / (1.0 + math.exp(-(k * tilt - w[W_SMOFF])))
    s_vf = 1.0 / (1.0 + math.exp(-(k * (e_v - w[W_KAPPA] * e_th) - w[W_VFOFF])))
    rest = 1.0 - e_v
    if rest < 0.0:
        rest = 0.0
    rest = rest + 1e-8
    s_lqr = 1.0 / (1.0 + math.exp(-(k * (1.0 - tilt) - w[W_LQROFF]))) * (rest * rest)
    return s_sm, s_vf, s_lqr


@njit(cache=True, error_model="numpy")
def _heuristic(x: float, dx: float, th: float, dth: float, w: np.ndarray, plant: np.ndarray) -> int:
    """argmax of the preference scores (the first of equal scores, as np.argmax)."""
    s0, s1, s2 = _scores(x, dx, th, dth, w, plant)
    best, top = 0, s0
    if s1 > top:
        best, top = 1, s1
    if s2 > top:
        best = 2
    return best


@njit(cache=True, error_model="numpy")
def _reward(
    x: float,
    dx: float,
    th: float,
    dth: float,
    v_prev: float,
    idx: int,
    u: float,
    w: np.ndarray,
    plant: np.ndarray,
    pref_on: bool,
    force_on: bool,
) -> tuple[float, float]:
    """reward.shaped_reward for one state after the step, before the difficulty: (r, V)."""
    v = _dot4(x * x, dx * dx, th * th, dth * dth, w, W_V)
    if math.isnan(v_prev):
        v_prev = v
    qx = x / w[W_SIGX]
    qt = th / w[W_SIGTH]
    h_x = math.exp(-0.5 * (qx * qx))
    h_th = math.exp(-0.5 * (qt * qt))
    r = (
        w[W_ALIVE]
        - w[W_STATES] * v
        + w[W_PROG] * (v_prev - v)
        + w[W_CENTER] * h_x
        + w[W_THETA] * h_th
        + w[W_ORIGIN] * h_x * h_th
    )
    if pref_on:
        if idx < -3 or idx > 2:
            raise IndexError("controller index out of range for the preference term")
        s0, s1, s2 = _scores(x, dx, th, dth, w, plant)
        t = w[W_TEMP]
        z0, z1, z2 = s0 / t, s1 / t, s2 / t
        top = max(z0, max(z1, z2))
        e0, e1, e2 = math.exp(z0 - top), math.exp(z1 - top), math.exp(z2 - top)
        total = (e0 + e1) + e2
        pick = idx % 3
        e = e0 if pick == 0 else (e1 if pick == 1 else e2)
        r = r + w[W_PREF] * (math.log(e / total + w[W_EPS]) + w[W_SHIFT])
    if force_on:
        r = r - w[W_FORCE] * (u * u)
    return r, v


# -- blocks of rows ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _sincos(m: int, th: np.ndarray, sn: np.ndarray, cs: np.ndarray) -> None:
    for j in range(m):
        sn[j] = math.sin(th[j])
        cs[j] = math.cos(th[j])


@njit(cache=True, error_model="numpy")
def _accel(
    x: float, dx: float, dth: float, s: float, c: float, u: float, q: tuple[float, ...]
) -> tuple[float, float]:
    """plant.accelerations with the wall force, for one row; q = _plant_constants(plant)."""
    mp, l, b, d, g, inertia, mass, x_max, onset, wall_k, wall_c = q
    if x > onset:
        fw = -wall_k * (x - x_max) - wall_c * (0.0 if dx < 0.0 else dx)
    elif x < -onset:
        fw = -wall_k * (x + x_max) - wall_c * (0.0 if dx > 0.0 else dx)
    else:
        fw = 0.0
    f = u + fw
    mlc = mp * l * c
    phi = inertia * mass - mlc * mlc
    dth2 = dth * dth
    ddx = (
        inertia * mp * l * s * dth2
        - inertia * b * dx
        - mp * mp * l * l * g * c * s
        + mp * l * d * c * dth
        + inertia * f
    ) / phi
    ddth = (
        -mp * mp * l * l * dth2 * s * c
        + mass * mp * g * l * s
        + mp * l * b * dx * c
        - d * mass * dth
        - mp * l * c * f
    ) / phi
    return ddx, ddth


@njit(cache=True, error_model="numpy")
def _plant_constants(plant: np.ndarray) -> tuple[float, ...]:
    return (
        plant[P_MP],
        plant[P_L],
        plant[P_B],
        plant[P_D],
        plant[P_G],
        plant[P_INERTIA],
        plant[P_MASS],
        plant[P_XMAX],
        plant[P_ONSET],
        plant[P_WK],
        plant[P_WC],
    )


@njit(cache=True, error_model="numpy")
def _integrate(
    j: int,
    ddx: float,
    ddth: float,
    x: np.ndarray,
    dx: np.ndarray,
    th: np.ndarray,
    dth: np.ndarray,
    dt: float,
    v_max: float,
    dth_max: float,
) -> None:
    """The semi-implicit Euler update of plant.step with the rate limits, for row j."""
    dxj = dx[j] + ddx * dt
    x[j] = x[j] + dxj * dt
    dthj = dth[j] + ddth * dt
    th[j] = th[j] + dthj * dt
    dx[j] = _clip(dxj, -v_max, v_max)
    dth[j] = _clip(dthj, -dth_max, dth_max)


@njit(cache=True, error_model="numpy")
def _advance(
    m: int,
    x: np.ndarray,
    dx: np.ndarray,
    th: np.ndarray,
    dth: np.ndarray,
    sn: np.ndarray,
    cs: np.ndarray,
    u: np.ndarray,
    plant: np.ndarray,
    noise: np.ndarray,
    rows: np.ndarray,
    k: int,
    has_noise: bool,
) -> None:
    """plant.step for the block's first m rows, in place: u is the total force on the cart
    (clipped force plus any disturbance); sn, cs hold sin, cos of th on entry and are stale on
    exit. noise[rows[j], k] (substeps, 2) is added to (ddx, ddtheta) when has_noise.

    The two loops differ only in the noise: a loop without a branch or a gather vectorises."""
    q = _plant_constants(plant)
    dt, v_max, dth_max = plant[P_DT], plant[P_VMAX], plant[P_DTHMAX]
    for sub in range(int(plant[P_SUB])):
        if sub > 0:
            _sincos(m, th, sn, cs)
        if has_noise:
            for j in range(m):
                ddx, ddth = _accel(x[j], dx[j], dth[j], sn[j], cs[j], u[j], q)
                i = rows[j]
                ddx, ddth = ddx + noise[i, k, sub, 0], ddth + noise[i, k, sub, 1]
                _integrate(j, ddx, ddth, x, dx, th, dth, dt, v_max, dth_max)
        else:
            for j in range(m):
                ddx, ddth = _accel(x[j], dx[j], dth[j], sn[j], cs[j], u[j], q)
                _integrate(j, ddx, ddth, x, dx, th, dth, dt, v_max, dth_max)


@njit(cache=True, error_model="numpy")
def _work(n: int) -> tuple[np.ndarray, ...]:
    """x, dx, th, dth, sin, cos, force work arrays and the row ids of one block."""
    return (
        np.empty(n),
        np.empty(n),
        np.empty(n),
        np.empty(n),
        np.empty(n),
        np.empty(n),
        np.empty(n),
        np.empty(n, np.int64),
    )


@njit(cache=True, error_model="numpy")
def _load(
    m: int,
    src: np.ndarray,
    rows: np.ndarray,
    x: np.ndarray,
    dx: np.ndarray,
    th: np.ndarray,
    dth: np.ndarray,
) -> None:
    for j in range(m):
        i = rows[j]
        x[j], dx[j], th[j], dth[j] = src[i, 0], src[i, 1], src[i, 2], src[i, 3]


@njit(cache=True, error_model="numpy")
def _store(
    j: int, dst: np.ndarray, i: int, x: np.ndarray, dx: np.ndarray, th: np.ndarray, dth: np.ndarray
) -> None:
    dst[i, 0], dst[i, 1], dst[i, 2], dst[i, 3] = x[j], dx[j], th[j], dth[j]


# -- entry points -----------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def rollout_step(
    k: int,
    s: np.ndarray,
    idx_in: np.ndarray,
    u_in: np.ndarray,
    force_mode: bool,
    alive: np.ndarray,
    length: np.ndarray,
    states: np.ndarray,
    indices: np.ndarray,
    forces: np.ndarray,
    f_dist: np.ndarray,
    noise: np.ndarray,
    has_dist: bool,
    has_noise: bool,
    plant: np.ndarray,
    gains: np.ndarray,
    w: np.ndarray,
    reward_on: bool,
    pref_on: bool,
    force_on: bool,
    difficulty: float,
    v_prev: np.ndarray,
    returns: np.ndarray,
) -> int:
    """Control step k of `rollout.rollout` after the scheduler: forces (from indices `idx_in`,
    or forces `u_in` when force_mode), plant, reward, failure, all recorded in place in the
    time-major buffers states (K+1, N, 4), indices and forces (K, N); s (N, 4) becomes the new
    states. Frozen episodes only copy their state. Returns how many are alive."""
    n = s.shape[0]
    x, dx, th, dth, sn, cs, u, rows = _work(BLOCK)
    f_max, fail = plant[P_FMAX], plant[P_FAIL]
    live = np.empty(n, np.int64)
    n_live = 0
    for i in range(n):
        if alive[i]:
            live[n_live] = i
            n_live += 1
        else:
            states[k + 1, i, :] = s[i, :]
    for b0 in range(0, n_live, BLOCK):
        m = min(BLOCK, n_live - b0)
        rows[:m] = live[b0 : b0 + m]
        _load(m, s, rows, x, dx, th, dth)
        _sincos(m, th, sn, cs)
        for j in range(m):
            i = rows[j]
            if force_mode:
                f = _clip(u_in[i], -f_max, f_max)
            else:
                f = _force(idx_in[i], x[j], dx[j], th[j], dth[j], sn[j], cs[j], gains, plant)
                indices[k, i] = idx_in[i]
            forces[k, i] = f
            u[j] = f + f_dist[i, k] if has_dist else f
        _advance(m, x, dx, th, dth, sn, cs, u, plant, noise, rows, k, has_noise)
        for j in range(m):
            i = rows[j]
            _store(j, s, i, x, dx, th, dth)
            states[k + 1, i, :] = s[i, :]
            if reward_on:
                idx = 0 if force_mode else idx_in[i]
                r, v = _reward(
                    x[j],
                    dx[j],
                    th[j],
                    dth[j],
                    v_prev[i],
                    idx,
                    forces[k, i],
                    w,
                    plant,
                    pref_on,
                    force_on,
                )
                returns[i] = returns[i] + difficulty * r
                v_prev[i] = v
            length[i] += 1
            if abs(th[j]) > fail:
                alive[i] = False
    n_alive = 0
    for i in range(n):
        n_alive += alive[i]
    return n_alive


@njit(cache=True, error_model="numpy")
def batch_step(
    s: np.ndarray,
    idx_in: np.ndarray,
    a_in: np.ndarray,
    force_mode: bool,
    plant: np.ndarray,
    gains: np.ndarray,
    w: np.ndarray,
    pref_on: bool,
    force_on: bool,
    difficulty: np.ndarray,
    v_prev: np.ndarray,
    nxt: np.ndarray,
    obs: np.ndarray,
    reward: np.ndarray,
    terminated: np.ndarray,
    force: np.ndarray,
) -> bool:
    """One `CartPoleBatch.step`: controller indices `idx_in` (or actions `a_in` in [-1, 1] when
    force_mode) to next states, float32 observations, rewards, failures, forces; v_prev is
    updated in place. False, with nothing changed, when an index is outside 0..2."""
    n = s.shape[0]
    if not force_mode:
        for i in range(n):
            if idx_in[i] < 0 or idx_in[i] > 2:
                return False
    x, dx, th, dth, sn, cs, u, rows = _work(BLOCK)
    no_noise = np.zeros((1, 1, 1, 2))
    f_max, fail = plant[P_FMAX], plant[P_FAIL]
    for b0 in range(0, n, BLOCK):
        m = min(BLOCK, n - b0)
        for j in range(m):
            rows[j] = b0 + j
        _load(m, s, rows, x, dx, th, dth)
        _sincos(m, th, sn, cs)
        for j in range(m):
            i = rows[j]
            if force_mode:
                f = f_max * _clip(a_in[i], -1.0, 1.0)
            else:
                f = _force(idx_in[i], x[j], dx[j], th[j], dth[j], sn[j], cs[j], gains, plant)
            force[i] = f
            u[j] = _clip(f, -f_max, f_max)
        _advance(m, x, dx, th, dth, sn, cs, u, plant, no_noise, rows, 0, False)
        _sincos(m, th, sn, cs)
        for j in range(m):
            i = rows[j]
            _store(j, nxt, i, x, dx, th, dth)
            idx = 0 if force_mode else idx_in[i]
            r, v = _reward(
                x[j], dx[j], th[j], dth[j], v_prev[i], idx, force[i], w, plant, pref_on, force_on
            )
            reward[i] = difficulty[i] * r
            v_prev[i] = v
            terminated[i] = abs(th[j]) > fail
            obs[i, 0] = np.float32(x[j] / plant[P_XMAX])
            obs[i, 1] = np.float32(dx[j] / plant[P_VMAX])
            obs[i, 2] = np.float32(cs[j])
            obs[i, 3] = np.float32(sn[j])
            obs[i, 4] = np.float32(dth[j] / plant[P_DTHMAX])
    return True


@njit(cache=True, error_model="numpy")
def simulate(
    s0: np.ndarray,
    cand: np.ndarray,
    steps: int,
    hold_idx: np.ndarray,
    hold_len: np.ndarray,
    base_code: np.ndarray,
    plant: np.ndarray,
    gains: np.ndarray,
    w: np.ndarray,
    cost: np.ndarray,
    failed_score: float,
    score: np.ndarray,
) -> None:
    """The oracle's `simulate`, fused: row r follows candidate cand[r] (hold controller
    hold_idx for hold_len steps, then base_code: 0..2 a controller, -1 the heuristic) for
    `steps` periods; score[r] = its docs/model.md §8 cost, or failed_score - t if it fails at t."""
    n = s0.shape[0]
    x, dx, th, dth, sn, cs, u, rows = _work(BLOCK)
    acc = np.empty(BLOCK)
    fail = plant[P_FAIL]
    no_noise = np.zeros((1, 1, 1, 2))
    for b0 in range(0, n, BLOCK):
        m = min(BLOCK, n - b0)
        for j in range(m):
            rows[j] = b0 + j
            acc[j] = 0.0
        _load(m, s0, rows, x, dx, th, dth)
        for t in range(steps):
            _sincos(m, th, sn, cs)
            for j in range(m):
                c = cand[rows[j]]
                if t < hold_len[c]:
                    idx = hold_idx[c]
                elif base_code[c] < 0:
                    idx = _heuristic(x[j], dx[j], th[j], dth[j], w, plant)
                else:
                    idx = base_code[c]
                f = _force(idx, x[j], dx[j], th[j], dth[j], sn[j], cs[j], gains, plant)
                stage = _dot4(x[j] * x[j], dx[j] * dx[j], th[j] * th[j], dth[j] * dth[j], cost, C_P)
                acc[j] = acc[j] + (stage + cost[C_R] * (f * f)) * cost[C_T]
                u[j] = f
            _advance(m, x, dx, th, dth, sn, cs, u, plant, no_noise, rows, 0, False)
            j = 0
            while j < m:  # a failed row leaves the block: the last one takes its place
                if abs(th[j]) > fail:
                    score[rows[j]] = failed_score - t
                    m -= 1
                    x[j], dx[j], th[j], dth[j] = x[m], dx[m], th[m], dth[m]
                    rows[j], acc[j] = rows[m], acc[m]
                else:
                    j += 1
            if m == 0:
                break
        for j in range(m):
            sq = _dot4(x[j] * x[j], dx[j] * dx[j], th[j] * th[j], dth[j] * dth[j], cost, C_P)
            score[rows[j]] = acc[j] + sq


@njit(cache=True, error_model="numpy")
def step_one(state: np.ndarray, force: float, plant: np.ndarray, out: np.ndarray) -> bool:
    """plant.step for one state (4,) into out (4,); False (out untouched) if state is not finite."""
    for q in range(4):
        if not math.isfinite(state[q]):
            return False
    work = np.empty(8)
    x, dx, th, dth, sn, cs, u = (
        work[0:1],
        work[1:2],
        work[2:3],
        work[3:4],
        work[4:5],
        work[5:6],
        work[6:7],
    )
    rows = np.zeros(1, np.int64)
    x[0], dx[0], th[0], dth[0] = state[0], state[1], state[2], state[3]
    sn[0], cs[0] = math.sin(th[0]), math.cos(th[0])
    u[0] = _clip(force, -plant[P_FMAX], plant[P_FMAX])
    _advance(1, x, dx, th, dth, sn, cs, u, plant, np.zeros((1, 1, 1, 2)), rows, 0, False)
    out[0], out[1], out[2], out[3] = x[0], dx[0], th[0], dth[0]
    return True


@njit(cache=True, error_model="numpy")
def force_one(state: np.ndarray, idx: int, gains: np.ndarray, plant: np.ndarray) -> float:
    """controllers.controller_force for one state (4,) (a NaN state gives NaN, as numpy does)."""
    th = state[2]
    return _force(idx, state[0], state[1], th, state[3], math.sin(th), math.cos(th), gains, plant)


@njit(cache=True, error_model="numpy")
def observe(states: np.ndarray, plant: np.ndarray, obs: np.ndarray) -> None:
    """observation.observe into obs (N, 5) float32."""
    for i in range(states.shape[0]):
        th = states[i, 2]
        obs[i, 0] = np.float32(states[i, 0] / plant[P_XMAX])
        obs[i, 1] = np.float32(states[i, 1] / plant[P_VMAX])
        obs[i, 2] = np.float32(math.cos(th))
        obs[i, 3] = np.float32(math.sin(th))
        obs[i, 4] = np.float32(states[i, 3] / plant[P_DTHMAX])
