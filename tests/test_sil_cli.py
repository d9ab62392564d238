"""`csched-sil`: usage errors are one line and exit 2; a virtual run prints its table and JSON."""

from __future__ import annotations

import json

import pytest

from csched.firmware_sim.cli import main
from csched.runtime.can import default_config, has_vcan, options_without_vcan


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--fault", "flood:p=1"], "unknown fault"),
        (["--fault", "drop"], "p in [0, 1]"),
        (["--safe-controller", "hold"], "safe-controller"),
        (["--interface", "virtual", "--netns"], "--netns"),
        (["--n", "0"], "argument --n: must be an integer >= 1 and <= 350"),
        (["--seed", "-1"], "argument --seed: must be an integer >= 0"),
        (["--reply-timeout", "0"], "argument --reply-timeout: must be a finite number > 0"),
        (["--steps", "0"], "argument --steps"),
        (["--fallback-after", "-3"], "argument --fallback-after"),
        (["--rt-priority", "100"], "argument --rt-priority"),
        (["--interface", "tpu"], "argument --interface: invalid choice"),
        (["--interface", "slcan"], "needs a channel"),
        (["--interface", "slcan", "--channel", "socket://10.0.0.1:1"], "loopback"),
    ],
)
def test_bad_options_are_one_line_errors(policy_file, capsys, extra, words):
    assert main([str(policy_file), *extra]) == 2
    line = _error_line(capsys)
    assert line.startswith("csched-sil: error:") and words in line


@pytest.mark.parametrize(
    ("flag", "make", "words"),
    [
        ("--json", lambda d: d, "is a directory"),
        ("--json", lambda d: d / "afile" / "sil.json", "is not a directory"),
        ("--trace", lambda d: d / "bus.txt", "unknown trace format"),
        ("--trace", lambda d: d, "unknown trace format"),
        ("--trace", lambda d: d / "afile" / "bus.blf", "is not a directory"),
        ("--work-dir", lambda d: d / "afile", "not a directory"),
    ],
)
def test_output_paths_are_checked_before_any_work(policy_file, tmp_path, capsys, flag, make, words):
    (tmp_path / "afile").write_text("")
    argv = [str(policy_file), "--interface", "virtual", "--n", "1", flag, str(make(tmp_path))]
    assert main(argv) == 2
    line = _error_line(capsys)
    assert line.startswith(f"csched-sil: error: {flag}") and words in line
    assert capsys.readouterr().out == ""  # nothing ran


def test_a_policy_is_needed_unless_cleaning_up(capsys, policy_file):
    assert main([]) == 2
    assert "POLICY" in _error_line(capsys)
    assert main([str(policy_file), "--cleanup"]) == 2
    assert "--cleanup takes no policy" in _error_line(capsys)


def test_bad_policy_and_ics_files(tmp_path, capsys, force_policy_file, policy_file):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a policy")
    assert main([str(junk), "--interface", "virtual"]) == 2
    assert str(junk) in _error_line(capsys)
    assert main([str(force_policy_file), "--interface", "virtual"]) == 2
    assert "index" in _error_line(capsys)
    bad_ics = tmp_path / "ics.csv"
    bad_ics.write_text("x,dx,theta\n1,2,3\n")
    assert main([str(policy_file), "--interface", "virtual", "--ics", str(bad_ics)]) == 2
    assert "missing column" in _error_line(capsys)


def test_virtual_run_prints_the_table_and_writes_json(policy_file, tmp_path, capsys):
    out = tmp_path / "sil.json"
    argv = [str(policy_file), "--interface", "virtual", "--n", "2", "--steps", "30"]
    assert main([*argv, "--fault", "drop:p=0.2", "--json", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "agreement with c.rollout" in text and "frames sent 60" in text
    d = json.loads(out.read_text())
    assert d["episodes"] == 2 and len(d["per_episode"]) == 2 and d["faults"] == "drop:p=0.2"
    assert d["frames"]["lost"] == d["fault_counts"]["drop"]
    assert d["complete"] and d["error"] is None


def test_json_dash_writes_the_report_to_stdout_and_the_table_to_stderr(policy_file, capsys):
    argv = [str(policy_file), "--interface", "virtual", "--n", "1", "--steps", "20"]
    assert main([*argv, "--json", "-", "--no-progress"]) == 0
    captured = capsys.readouterr()
    d = json.loads(captured.out)
    assert d["episodes"] == 1 and d["frames"]["sent"] == 20
    assert "agreement with c.rollout" in captured.err


def test_quantisation_report(policy_file, tmp_path, capsys):
    out = tmp_path / "q.json"
    assert (
        main([str(policy_file), "--quantisation", "--n", "5", "--steps", "50", "--json", str(out)])
        == 0
    )
    d = json.loads(out.read_text())
    assert d["episodes"] == 5 and 0 < d["decisions"] <= 250
    assert set(d["float"]) == set(d["frames"]) >= {"failures", "mean_cost"}
    assert 0 <= d["decision_flips"] <= d["decisions"]


def test_without_vcan_and_root_the_options_are_named():
    if has_vcan():
        pytest.skip("optional: vcan0 exists here, so socketcan is the default")
    assert default_config(root=False).interface == "virtual"
    assert default_config(root=True).interface == "udp_multicast"
    text = options_without_vcan()
    assert "--interface virtual" in text and "setup-vcan.sh" in text and "--netns" in text
