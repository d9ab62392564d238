"""`csched-export`: files written and verified, bad input refused in one line with exit 2."""

from __future__ import annotations

import os

import pytest
import torch

import csched as c
from csched.export.cli import main
from csched.export.cortexm import missing_tools


def _files(d):
    return sorted(p.name for p in d.iterdir()) if d.exists() else []


def test_exports_all_and_prints_the_parity_table(policy_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main([str(policy_file), "--to", "all", "-o", str(out)]) == 0
    assert _files(out) == ["csched_policy.h", "csched_policy.onnx", "csched_policy_state.onnx"]
    text = capsys.readouterr().out
    assert "PASSED" in text and "10071 states" in text
    for backend in ("onnxruntime (obs)", "onnxruntime (state)", "C (gcc, ctypes)"):
        assert backend in text
    if missing_tools():  # the run is skipped with a note; CI has the tools and runs it
        assert "Cortex-M4F run skipped: needs" in text
    else:
        assert (
            "Cortex-M4F (QEMU mps2-an386, csched_policy.h): 1071 states, 0 index mismatches" in text
        )
    assert os.stat(out / "csched_policy.h").st_mode & 0o044  # readable by others


def test_c_only_with_name_int8_and_json(policy_file, tmp_path, capsys):
    import json

    out = tmp_path / "out"
    rc = main(
        [
            str(policy_file),
            "--to",
            "c",
            "--int8",
            "--name",
            "sched8",
            "-o",
            str(out),
            "--json",
            "--no-target",
            "--states",
            "1000",
        ]
    )
    assert rc == 0 and _files(out) == ["sched8.h"]
    payload = json.loads(capsys.readouterr().out)
    assert payload["passed"] and payload["int8"]["episodes"] == 350
    assert "#define SCHED8_INT8 1" in (out / "sched8.h").read_text()


def test_no_verify_writes_without_a_table(force_policy_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main([str(force_policy_file), "--to", "onnx", "-o", str(out), "--no-verify"]) == 0
    assert _files(out) == ["csched_policy.onnx", "csched_policy_state.onnx"]
    assert capsys.readouterr().out == ""


def test_onnx_only_needs_no_c_compiler(policy_file, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    out = tmp_path / "out"
    assert main([str(policy_file), "--to", "onnx", "-o", str(out), "--states", "1000"]) == 0
    text = capsys.readouterr().out
    assert "onnxruntime (state)" in text and "C (gcc" not in text and "PASSED" in text


def test_missing_compiler_is_one_line(policy_file, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    monkeypatch.setenv("CSCHED_EXPORT_CACHE", str(tmp_path / "cache"))
    assert main([str(policy_file), "--to", "c", "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'gcc' not found" in err[0]
    assert _files(tmp_path / "out") == []


def test_failed_verification_exits_1_and_writes_nothing(policy_file, tmp_path, capsys, monkeypatch):
    """A generator bug (here: the header of another policy) is caught and nothing is written."""
    import csched.export.pipeline as pipeline

    torch.manual_seed(99)
    impostor = c.PolicyArtifact(c.SchedulerPolicy())
    real = pipeline.write_c_header
    monkeypatch.setattr(
        pipeline, "write_c_header", lambda _a, *args, **kw: real(impostor, *args, **kw)
    )
    out = tmp_path / "out"
    rc = main([str(policy_file), "-o", str(out), "--no-target", "--states", "1000"])
    assert rc == 1 and _files(out) == []
    captured = capsys.readouterr()
    assert "FAILED" in captured.out and "nothing written" in captured.err


def _write_bad(kind, tmp_path):
    path = tmp_path / f"{kind}.pt"
    torch.manual_seed(0)
    art = c.PolicyArtifact(c.SchedulerPolicy())
    data = art.to_dict()
    if kind == "foreign":
        path.write_text("x,dx,theta,dtheta\n0,0,0,0\n")
    elif kind == "pickle":
        torch.save({"format": "csched-policy", "payload": os.system}, path)
    elif kind == "shapes":
        data["state_dict"]["net.0.weight"] = torch.zeros(3, 3)
        torch.save(data, path)
    elif kind == "nan":
        data["state_dict"]["net.2.bias"][0] = float("nan")
        torch.save(data, path)
    return path


@pytest.mark.parametrize("kind", ["missing", "foreign", "pickle", "shapes", "nan"])
def test_bad_policy_files_give_one_line_and_exit_2(kind, tmp_path, capsys):
    path = _write_bad(kind, tmp_path)
    out = tmp_path / "out"
    assert main([str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("csched-export: error: ") and str(path) in err[0]
    assert not out.exists()


def test_unwritable_output_directory(policy_file, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main([str(policy_file), "-o", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot write to output directory" in err[0]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--name", "int"], "reserved word"),
        (["--name", "9lives"], "not a C identifier"),
        (["--to", "onnx", "--int8"], "--int8 quantises the C header"),
        (["--states", "10"], "--states must be >= 1000"),
    ],
)
def test_bad_options(policy_file, tmp_path, capsys, args, message):
    assert main([str(policy_file), "-o", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "o").exists() or _files(tmp_path / "o") == []
