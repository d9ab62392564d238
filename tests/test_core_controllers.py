"""Controller laws against hand computation, and force-by-index semantics."""

import math

import numpy as np
import pytest

import csched as c


def hand_sm(s, p=c.DEFAULT_PLANT, g=c.DEFAULT_GAINS):
    x, dx, th, dth = s
    inertia = p.J + p.m * p.l**2
    dth_r = -g.sm_lambda * dth
    cos = math.cos(th)
    ddx_r = (
        0.0
        if abs(cos) < 1e-3
        else (-inertia * dth_r + p.m * p.g * p.l * math.sin(th)) / (p.m * p.l * cos)
    )
    u_hat = (
        (p.M + p.m) * ddx_r + p.m * p.l * cos * dth_r - p.m * p.l * math.sin(th) * dth**2 + p.b * dx
    )
    sigma = dth + g.sm_lambda * th
    return u_hat + g.sm_gamma * max(-1.0, min(1.0, sigma / g.sm_phi))


@pytest.mark.parametrize(
    "s",
    [(0.1, 0.2, 0.3, -0.4), (0.0, 0.0, 0.5, 0.0), (-1.0, 1.0, -1.2, 3.0), (0, 0, math.pi / 2, 1.0)],
)
def test_sliding_mode_matches_hand_formula(s):
    assert c.sliding_mode_force(np.array([s]))[0] == pytest.approx(hand_sm(s), rel=1e-12)


def test_linear_laws():
    s = np.array([[0.1, -0.2, 0.05, 0.3]])
    k = np.array(c.ControllerGains().lqr)
    assert c.linear_force(s, c.ControllerGains().lqr)[0] == pytest.approx(-(k @ s[0]))
    forces = c.all_forces(s)
    assert forces.shape == (1, 3)
    assert forces[0, c.VF] == pytest.approx(-(np.array(c.ControllerGains().vf) @ s[0]))


def test_controller_force_clips_and_rejects_bad_index():
    s = np.array([[0.0, 0.0, 0.5, 0.0]] * 4)
    f = c.controller_force(s, np.array([0, 1, 2, 7]))
    assert np.all(np.abs(f[:3]) <= 4.0)
    assert f[1] == 4.0  # VF at theta = 0.5 wants 76 N
    assert f[3] == 0.0
    assert c.controller_force(s[:1], -1)[0] == 0.0
