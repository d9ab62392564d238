"""The compile cache: private to the user, keyed by source + compiler + flags, verified before a
library is loaded (a planted library never runs), bounded with least-recently-used eviction."""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import stat
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import csched as c
from csched.errors import OperationError
from csched.export import CPolicy, build_shared, write_c_header
from csched.export.cache import (
    CACHE_ENV,
    CompileCache,
    check_private_dir,
    default_cache_dir,
    sha256_file,
)
from csched.export.cli import main

NOBODY = 65534


@pytest.fixture
def cache(tmp_path, monkeypatch):
    root = tmp_path / "cache"
    monkeypatch.setenv(CACHE_ENV, str(root))
    return root


def _header(tmp_path, prefix, seed):
    """A header no other test builds (a fresh prefix and weights), so this process has not
    loaded a library of that name yet (dlopen would hand back the loaded one)."""
    torch.manual_seed(seed)
    return write_c_header(c.PolicyArtifact(c.SchedulerPolicy(hidden=(8,))), tmp_path, prefix)


def _planted_library(tmp_path, marker):
    """A shared library whose constructor writes `marker`: what an attacker would plant."""
    src = tmp_path / "evil.c"
    src.write_text(
        "#include <stdio.h>\n"
        "__attribute__((constructor)) static void run(void) {\n"
        f'    FILE *f = fopen("{marker}", "w"); if (f) {{ fputs("ran", f); fclose(f); }}\n'
        "}\nint planted(void) { return 1; }\n"
    )
    lib = tmp_path / "evil.so"
    subprocess.run(["gcc", "-shared", "-fPIC", str(src), "-o", str(lib)], check=True)
    return lib


def test_location_follows_the_environment(tmp_path, monkeypatch):
    monkeypatch.delenv(CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "csched" / "export"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/dir")  # invalid per the XDG spec: ignored
    assert default_cache_dir() == Path.home() / ".cache" / "csched" / "export"
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "mine"))
    assert default_cache_dir() == tmp_path / "mine"


def test_a_relative_cache_path_is_refused_in_one_line(tmp_path, monkeypatch, capsys, policy_file):
    """It would name another directory in every working directory (and the linker runs in a
    build directory of its own): refused before anything is made."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv(CACHE_ENV, "rel-cache")
    out = tmp_path / "out"
    assert main([str(policy_file), "--to", "c", "-o", str(out), "--no-target"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(
        f"csched-export: error: {CACHE_ENV}='rel-cache' is a relative path; set it to an absolute"
    ), err
    assert not (tmp_path / "rel-cache").exists() and not out.exists()


def test_cache_is_private_reused_and_keyed_by_source_compiler_and_flags(tmp_path, cache):
    old = os.umask(0)  # even a permissive umask gives a private directory and files
    try:
        header = _header(tmp_path, "keyed", 1)
        lib = build_shared(header, "keyed")
    finally:
        os.umask(old)
    assert lib.parent == cache and stat.S_IMODE(cache.stat().st_mode) == 0o700
    assert stat.S_IMODE(lib.stat().st_mode) == 0o600
    record = json.loads(lib.with_suffix(".json").read_text())
    assert record["library_sha256"] == sha256_file(lib) and "gcc" in record["compiler"]
    inode = lib.stat().st_ino
    assert build_shared(header, "keyed") == lib and lib.stat().st_ino == inode  # reused
    assert build_shared(header, "keyed", opt="-O1") != lib  # other flags: another entry
    if shutil.which("clang"):
        assert build_shared(header, "keyed", cc="clang") not in (lib,)  # another compiler
    (tmp_path / "other").mkdir()
    assert build_shared(_header(tmp_path / "other", "keyed", 2), "keyed") != lib  # other source
    assert CPolicy(lib, "keyed").select(np.zeros(4)) in (0, 1, 2)


@pytest.mark.parametrize("tamper", ["other owner", "wrong source hash", "swapped library"])
def test_a_planted_library_is_never_loaded(tmp_path, cache, tamper):
    """Plant a library whose constructor leaves a marker where build_shared would look; the
    build must not hand it out (it is rebuilt over), so loading the result runs no planted code."""
    if tamper == "other owner" and os.geteuid() != 0:
        pytest.skip("optional: chown to another owner needs root")
    marker = tmp_path / "marker"
    prefix = f"plant{abs(hash(tamper)) % 10_000}"
    header = _header(tmp_path, prefix, 3)
    lib = build_shared(header, prefix)
    record = lib.with_suffix(".json")
    evil = _planted_library(tmp_path, marker)
    control = tmp_path / "control.so"
    shutil.copy(evil, control)
    ctypes.CDLL(str(control))
    assert marker.read_text() == "ran"  # the planted constructor does run when loaded
    marker.unlink()

    shutil.copy(evil, lib)
    os.chmod(lib, 0o600)
    doc = json.loads(record.read_text())
    if tamper == "other owner":
        doc["library_sha256"] = sha256_file(lib)  # a perfect record: only the owner is wrong
        os.chown(lib, NOBODY, NOBODY)
    elif tamper == "wrong source hash":
        doc["library_sha256"] = sha256_file(lib)
        doc["source_sha256"] = "0" * 64
    record.write_text(json.dumps(doc))  # "swapped library": the old record, new bytes
    os.chmod(record, 0o600)

    rebuilt = build_shared(header, prefix)
    assert rebuilt == lib and rebuilt.stat().st_uid == os.geteuid()
    assert sha256_file(rebuilt) != sha256_file(evil)
    policy = CPolicy(rebuilt, prefix)
    assert policy.select(np.zeros(4)) in (0, 1, 2)
    assert not marker.exists(), "the planted library ran"


def test_a_cache_others_can_write_is_refused(tmp_path, monkeypatch, capsys, policy_file):
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, 0o775)
    with pytest.raises(OperationError, match=r"can be written by group or others \(mode 0775\)"):
        check_private_dir(shared)
    os.chmod(shared, 0o700)
    check_private_dir(shared)
    open_parent = tmp_path / "open"
    (open_parent / "cache").mkdir(parents=True)
    os.chmod(open_parent, 0o777)  # world-writable and not sticky: the cache could be swapped
    with pytest.raises(OperationError, match="above it can be written by others"):
        check_private_dir(open_parent / "cache")
    os.chmod(open_parent, 0o1777)  # sticky, like /tmp: fine
    check_private_dir(open_parent / "cache")
    if os.geteuid() == 0:
        os.chown(shared, NOBODY, NOBODY)
        with pytest.raises(OperationError, match=f"belongs to uid {NOBODY}, not to you"):
            check_private_dir(shared)
    # the CLI: one line, exit 2, nothing written; --no-cache does not touch the cache
    os.chmod(shared, 0o777)
    monkeypatch.setenv(CACHE_ENV, str(shared))
    out = tmp_path / "out"
    args = [str(policy_file), "--to", "c", "-o", str(out), "--no-target", "--states", "1000"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "compile cache" in err[0] and "--no-cache" in err[0]
    assert not out.exists()  # the export made it, and removes it when nothing was written
    before = sorted(shared.iterdir())
    assert main([*args, "--no-cache"]) == 0
    assert sorted(shared.iterdir()) == before and (out / "csched_policy.h").exists()


def test_least_recently_used_entries_are_evicted(tmp_path):
    cache = CompileCache(tmp_path / "lru", max_bytes=25_000)
    cache.open()
    now = time.time()

    def store(name, age_s):
        built = tmp_path / f"{name}.so"
        built.write_bytes(os.urandom(10_000))
        path = cache.store(built, name, name * 8, "src-" + name, {})
        os.utime(path.with_suffix(".json"), (now - age_s, now - age_s))
        return path

    a = store("a", 30)
    b = store("b", 20)
    assert a.exists() and b.exists()
    assert cache.lookup("a", "a" * 8, "src-a") == a  # a is used now: b is the oldest
    d = store("d", 10)
    assert a.exists() and d.exists() and not b.exists() and not b.with_suffix(".json").exists()
    assert sum(e.size() for e in cache.entries()) <= 25_000
    stale = tmp_path / "lru" / ".build-old"
    stale.mkdir()
    os.utime(stale, (now - 7200, now - 7200))
    fresh = tmp_path / "lru" / ".build-running"
    fresh.mkdir()
    cache.evict()
    assert not stale.exists() and fresh.exists()  # a killed build's leftovers, not a live one


def test_no_cache_builds_in_a_removed_private_directory(policy_file, tmp_path, cache, monkeypatch):
    import tempfile

    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    out = tmp_path / "out"
    args = [str(policy_file), "--to", "c", "-o", str(out), "--no-target", "--states", "1000"]
    assert main([*args, "--no-cache"]) == 0
    assert not cache.exists() and list(scratch.iterdir()) == []
    assert main(args) == 0 and len(list(cache.glob("lib*.so"))) == 1
