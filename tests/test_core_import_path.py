"""`import csched` is this package even where the working directory holds a folder named csched
(a clone of the repository run from its parent), not an empty namespace package."""

import subprocess
import sys


def test_a_folder_named_csched_in_the_working_directory_does_not_shadow_the_package(tmp_path):
    (tmp_path / "csched" / "docs").mkdir(parents=True)  # what a clone into ./csched looks like
    out = subprocess.run(
        [sys.executable, "-c", "import csched; print(csched.__file__); print(csched.CONTROLLERS)"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    init, controllers = out.stdout.splitlines()
    assert init.endswith("__init__.py") and not init.startswith(str(tmp_path))
    assert controllers == "('SM', 'VF', 'LQR')"
