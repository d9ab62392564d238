"""`csched-sil`: usage errors are one line and exit 2; a virtual run prints its table and JSON."""

from __future__ import annotations

import json

import pytest

from csched.firmware_sim.cli import main
from csched.runtime.bus import default_config, has_vcan, options_without_vcan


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
        (["--n", "0"], "--n must be"),
    ],
)
def test_bad_options_are_one_line_errors(policy_file, capsys, extra, words):
    assert main([str(policy_file), *extra]) == 2
    line = _error_line(capsys)
    assert line.startswith("csched-sil: error:") and words in line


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
