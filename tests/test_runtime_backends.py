"""Backends: torch, onnxruntime and C pick the same controller as the Python scheduler."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

import csched as c
from csched.errors import ConfigError
from csched.runtime import Backend, backend_names, make_backend
from csched.runtime.backend_onnx import OnnxBackend


def _states() -> np.ndarray:
    rng = np.random.default_rng(11)
    edge = np.array([[0, 0, 0, 0], [1.9, -2.7, 1.55, -9.9], [-1.9, 2.7, -1.55, 9.9]])
    return np.vstack((c.radius_ics(300, 1.0, rng), c.benchmark_ics()[:100], edge))


@pytest.fixture(params=["torch", "onnx", "c"])
def backend_name(request):
    if request.param == "c" and shutil.which("gcc") is None:
        pytest.skip("needs gcc (apt install gcc)")
    return request.param


def test_backend_matches_the_python_scheduler(backend_name, policy_file, tmp_path):
    backend = make_backend(
        backend_name, policy_file, **({} if backend_name == "torch" else {"work_dir": tmp_path})
    )
    assert isinstance(backend, Backend) and backend.name == backend_name
    states = _states()
    expected = c.load_policy(policy_file).scheduler()(states).tolist()
    got = [backend.select(s) for s in states]
    assert got == expected
    assert all(type(i) is int for i in got[:5])
    assert backend.select(list(states[0])) == expected[0]  # any 4-sequence


def test_c_backend_builds_in_the_work_dir(policy_file, tmp_path):
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc (apt install gcc)")
    backend = make_backend("c", policy_file, work_dir=tmp_path)
    assert (tmp_path / "csched_policy.h").exists() and backend.library.parent == tmp_path


def test_onnx_session_is_single_threaded_and_sequential(policy_file, tmp_path):
    backend = make_backend("onnx", policy_file, work_dir=tmp_path)
    assert isinstance(backend, OnnxBackend)
    opts = backend.session.get_session_options()
    assert opts.intra_op_num_threads == 1 and opts.inter_op_num_threads == 1
    assert (tmp_path / "policy.onnx").exists()


def test_make_backend_refuses_unknown_names_and_force_policies(force_policy_file, policy_file):
    assert {"c", "onnx", "torch"} <= set(backend_names())
    with pytest.raises(ConfigError, match="unknown backend 'tpu'"):
        make_backend("tpu", policy_file)
    with pytest.raises(ConfigError, match="index schedulers"):
        make_backend("torch", force_policy_file)
