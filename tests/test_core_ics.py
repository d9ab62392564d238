"""Initial-condition samplers and the IC CSV format, with its limits (docs/core.md)."""

import dataclasses
import os
import threading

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


def test_columns_in_any_order_extra_columns_crlf_and_bom(tmp_path):
    f = tmp_path / "ics.csv"
    f.write_bytes(b"\xef\xbb\xbfid, theta ,x,dtheta,dx\r\n7,0.1,0.5,0,-1\r\n\r\n8,-0.2,0,1,0\r\n")
    np.testing.assert_array_equal(c.load_ics(f), [[0.5, -1, 0.1, 0], [0, 0, -0.2, 1]])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("x,dx,theta\n0,0,0\n", "missing column"),
        ("", "missing column"),
        ("x,dx,theta,dtheta\n0,0,nan,0\n", r"bad.csv:2: theta is NaN or inf"),
        ("x,dx,theta,dtheta\n0,0,0,0\n0,zero,0,0\n", r"bad.csv:3: dx: not a number: 'zero'"),
        ("x,dx,theta,dtheta\n", "no initial conditions"),
        ("x,dx,theta,dtheta\n0,0,0\n", r"bad.csv:2: 3 fields, the header has 4"),
        ("x,dx,theta,dtheta\n0,0,0,0,0\n", r"bad.csv:2: 5 fields"),
        (
            "x,dx,theta,dtheta\n0,0,1e300,0\n",
            r"theta = 1e\+300 is outside .*±1.5708 \(theta_fail\)",
        ),
        ("x,dx,theta,dtheta\n2.5,0,0,0\n", r"x = 2.5 is outside the plant's range ±2 \(x_max\)"),
        ("x,dx,theta,dtheta\n0,-2.8,0,0\n", r"dx = -2.8 .*±2.75 \(v_max\)"),
        ("x,dx,theta,dtheta\n0,0,0,10.5\n", r"bad.csv:2: dtheta = 10.5 .*\(dtheta_max\)"),
        ("x,dx,theta,dtheta\n0,0,\0,0\n", r"bad.csv:2: "),
        (
            "x,dx,theta,dtheta\n0,0," + "1" * 131_072 + ",0\n",
            r"bad.csv:2: a line of more than 4096",
        ),
        ("," * 70 + "\n", "71 columns is over the limit of 64"),
        ("x,dx,theta,dtheta,x\n0,0,0,0,1.9\n", r"bad.csv: column\(s\) x appear more than once"),
    ],
)
def test_bad_ic_files_are_clear_errors(tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(c.InputError, match=match) as err:
        c.load_ics(f)
    assert "\n" not in str(err.value)


def test_ranges_follow_the_plant(tmp_path):
    f = tmp_path / "wide.csv"
    f.write_text("x,dx,theta,dtheta\n3.0,0,0,0\n")
    with pytest.raises(c.InputError, match="x_max"):
        c.load_ics(f)
    wide = dataclasses.replace(c.PlantParams(), x_max=4.0)
    assert c.load_ics(f, wide).tolist() == [[3.0, 0, 0, 0]]


def test_binary_file_is_refused(tmp_path):
    f = tmp_path / "model.csv"
    f.write_bytes(b"PK\x03\x04\xff\xfe\x00junk")
    with pytest.raises(c.InputError, match="not a UTF-8 text CSV"):
        c.load_ics(f)


def test_missing_ic_file(tmp_path):
    with pytest.raises(c.InputError, match=r"nope.csv: no such file"):
        c.load_ics(tmp_path / "nope.csv")


def test_special_files_are_refused_without_blocking(tmp_path):
    fifo = tmp_path / "ics.csv"
    os.mkfifo(fifo)
    for path in (fifo, "/dev/zero", tmp_path):
        errors: list[str] = []
        worker = threading.Thread(target=_append_error, args=(path, errors), daemon=True)
        worker.start()
        worker.join(timeout=10)
        assert not worker.is_alive(), f"{path} blocked"
        assert "not a regular file" in errors[0] or "is a directory" in errors[0]


def _append_error(path, errors):
    try:
        c.load_ics(path)
        errors.append("loaded")
    except c.InputError as exc:
        errors.append(str(exc))


def test_size_and_row_limits(tmp_path, monkeypatch):
    f = tmp_path / "ics.csv"
    c.save_ics(f, c.benchmark_ics(20))
    monkeypatch.setattr(initial, "IC_MAX_ROWS", 19)
    with pytest.raises(c.InputError, match="more than 19 rows"):
        c.load_ics(f)
    monkeypatch.setattr(initial, "IC_MAX_BYTES", 100)
    with pytest.raises(c.InputError, match="over the 100 byte limit"):
        c.load_ics(f)


def test_limits_leave_room_for_a_million_row_benchmark(tmp_path):
    f = tmp_path / "ics.csv"
    c.save_ics(f, c.box_ics(1000, 0))
    assert initial.IC_MAX_ROWS >= 1_000_000
    assert 2 * 1000 * f.stat().st_size <= initial.IC_MAX_BYTES
