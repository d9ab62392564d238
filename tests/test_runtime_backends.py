"""Backends: torch, onnxruntime and C pick the same controller as the Python scheduler."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from held_policy import held_policy, held_rollout

import csched as c
from csched.errors import ConfigError
from csched.export import CompileCache
from csched.export.cache import CACHE_ENV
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


def _make(name, policy, tmp_path):
    return make_backend(name, policy, **({} if name == "torch" else {"work_dir": tmp_path}))


def test_backends_hold_like_the_reference_scheduler(backend_name, tmp_path):
    """Along `c.rollout` of the held scheduler, reset per episode, every backend picks the
    rollout's index at every step (24 of them are holds, not the argmax)."""
    art = c.load_policy(held_policy(tmp_path))
    traj, holds = held_rollout(art, 4)
    assert holds > 10
    backend = _make(backend_name, held_policy(tmp_path), tmp_path)
    for ep in range(traj.n):
        backend.reset()
        got = [backend.select(s) for s in traj.states[ep, : traj.length[ep]]]
        assert got == traj.indices[ep, : traj.length[ep]].tolist(), f"episode {ep}"


def test_reset_forgets_the_held_index(backend_name, tmp_path):
    art = c.load_policy(held_policy(tmp_path))
    traj, _ = held_rollout(art, 4)
    plain = c.PolicyScheduler(art.policy, plant=art.plant)
    argmaxes = plain(traj.states[:, :-1].reshape(-1, 4)).reshape(traj.indices.shape)
    rows, steps = np.nonzero(traj.active_mask() & (traj.indices != argmaxes))
    ep, k = int(rows[0]), int(steps[0])  # a held step: its argmax is another controller
    backend = _make(backend_name, held_policy(tmp_path), tmp_path)
    for s in traj.states[ep, : k + 1]:
        held = backend.select(s)
    assert held == traj.indices[ep, k]
    backend.reset()
    argmax = int(plain(traj.states[ep, k][None])[0])
    assert backend.select(traj.states[ep, k]) == argmax != held
    assert backend.select(traj.states[ep, k]) == argmax  # and it holds that from now on


def test_c_backend_builds_in_the_work_dir(policy_file, tmp_path):
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc (apt install gcc)")
    backend = make_backend("c", policy_file, work_dir=tmp_path)
    assert (tmp_path / "csched_policy.h").exists() and backend.library.parent == tmp_path


def test_c_backend_needs_no_writable_cache_on_a_read_only_root(policy_file, tmp_path, monkeypatch):
    """Where the compile cache cannot be written, the library is built in a temporary directory,
    loaded, and the directory removed: nothing is written under the cache's location."""
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc (apt install gcc)")
    cache = tmp_path / "home" / ".cache"
    monkeypatch.setenv(CACHE_ENV, str(cache))
    assert CompileCache().writable()  # its parent tmp_path accepts files
    monkeypatch.setattr(CompileCache, "writable", lambda self: False)
    backend = make_backend("c", policy_file)
    ref = make_backend("torch", policy_file)
    states = _states()[:50]
    assert [backend.select(s) for s in states] == [ref.select(s) for s in states]
    assert not (tmp_path / "home").exists() and not backend.library.exists()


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
