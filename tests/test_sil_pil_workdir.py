"""The PIL work directory runs nothing planted: a directory others may write (or that is not the
user's) is refused before anything is built or booted, and an image that is not the one built
there (replaced, or writable by others) is rebuilt before QEMU runs it."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest

import csched as c
from csched.errors import OperationError
from csched.export.cortexm import missing_tools
from csched.firmware_sim.cli import main
from csched.firmware_sim.pil import build_firmware

pytestmark = [
    pytest.mark.needs_tool,
    pytest.mark.skipif(
        bool(missing_tools()),
        reason=f"needs {', '.join(missing_tools())} (apt install gcc-arm-none-eabi "
        "libnewlib-arm-none-eabi qemu-system-arm)",
    ),
]
NOBODY = 65534
PLANTED = b"\x7fELF not the firmware csched built"


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_replaced_or_open_image_is_rebuilt_before_it_runs(policy_file, tmp_path):
    art = c.load_policy(policy_file)
    work = tmp_path / "pil"
    built = build_firmware(art, work)
    record = json.loads((work / "firmware.key").read_text())
    assert record["elf_sha256"] == _sha(built.elf)
    assert os.stat(work).st_mode & 0o777 == 0o700
    good = _sha(built.elf)
    built.elf.write_bytes(PLANTED)  # same firmware.key, another image
    again = build_firmware(art, work)
    assert _sha(again.elf) == good, "the planted image was kept"
    os.chmod(again.elf, 0o777)  # anyone could have swapped it since
    mtime = again.elf.stat().st_mtime_ns
    rebuilt = build_firmware(art, work)
    assert rebuilt.elf.stat().st_mtime_ns != mtime and os.stat(rebuilt.elf).st_mode & 0o022 == 0
    reused = build_firmware(art, work)  # untouched: kept
    assert reused.elf.stat().st_mtime_ns == rebuilt.elf.stat().st_mtime_ns


@pytest.mark.parametrize("case", ["world-writable", "group-writable", "not yours"])
def test_a_work_dir_others_control_is_refused_before_anything_runs(policy_file, tmp_path, case):
    work = tmp_path / "pil"
    work.mkdir()
    if case == "not yours":
        if os.geteuid() != 0:
            pytest.skip("optional: giving a directory to another user needs root")
        os.chown(work, NOBODY, NOBODY)
        os.chmod(work, 0o755)
        match = f"belongs to uid {NOBODY}"
    else:
        os.chmod(work, 0o777 if case == "world-writable" else 0o770)
        match = "can be written by group or others"
    with pytest.raises(OperationError, match=f"PIL work dir .*{match}"):
        build_firmware(c.load_policy(policy_file), work)
    assert list(work.iterdir()) == []  # nothing written, nothing compiled


def test_cli_refuses_an_open_work_dir_in_one_line(policy_file, tmp_path, capsys):
    work = tmp_path / "pil"
    work.mkdir()
    os.chmod(work, 0o777)
    (work / "firmware.elf").write_bytes(PLANTED)
    args = [str(policy_file), "--backend", "pil", "--work-dir", str(work), "--n", "1"]
    assert main([*args, "--no-progress"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    errors = [line for line in err if line.startswith("csched-sil: error: ")]
    assert len(errors) == 1 and "PIL work dir" in errors[0] and "0777" in errors[0], err
    assert (work / "firmware.elf").read_bytes() == PLANTED and sorted(
        p.name for p in work.iterdir()
    ) == ["firmware.elf"]
