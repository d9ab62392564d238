"""Initial-condition samplers and the IC CSV format."""

import numpy as np
import pytest

import csched as c
from csched import initial


def test_radius_sampler_respects_difficulty_and_scale():
    ics = c.radius_ics(5000, 0.3, np.random.default_rng(0))
    scaled = np.linalg.norm(ics / initial.RADIUS_SCALE, axis=1)
    assert scaled.max() <= 0.3 + 1e-12
    assert scaled.mean() == pytest.approx(0.15, abs=0.01)  # U(0, c) radius
    assert np.all(np.abs(ics) <= initial.RADIUS_SCALE)
    per_env = c.radius_ics(3, np.array([0.01, 0.5, 1.0]), np.random.default_rng(1))
    assert np.linalg.norm(per_env[0] / initial.RADIUS_SCALE) <= 0.01


def test_benchmark_is_fixed_and_in_the_box():
    a, b = c.benchmark_ics(), c.benchmark_ics()
    np.testing.assert_array_equal(a, b)
    assert a.shape == (350, 4)
    assert np.all(a >= initial.BENCHMARK_LOW) and np.all(a <= initial.BENCHMARK_HIGH)
    assert not np.array_equal(c.benchmark_ics(seed=1), a)


def test_ic_csv_round_trip(tmp_path):
    ics = c.benchmark_ics(10)
    c.save_ics(tmp_path / "ics.csv", ics)
    np.testing.assert_array_equal(c.load_ics(tmp_path / "ics.csv"), ics)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("x,dx,theta\n0,0,0\n", "missing column"),
        ("x,dx,theta,dtheta\n0,0,nan,0\n", "NaN"),
        ("x,dx,theta,dtheta\n0,zero,0,0\n", "not a number"),
        ("x,dx,theta,dtheta\n", "no initial conditions"),
    ],
)
def test_bad_ic_files_are_clear_errors(tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(c.InputError, match=match):
        c.load_ics(f)


def test_missing_ic_file(tmp_path):
    with pytest.raises(c.InputError, match="cannot read"):
        c.load_ics(tmp_path / "nope.csv")
