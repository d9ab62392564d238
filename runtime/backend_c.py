"""The C backend: the exported header compiled to a host shared library, called through ctypes.

Built with the export package's own generator and build (`csched.export`), so the runtime runs
exactly the C a microcontroller would; states are rounded to float32 as on the target.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from csched.artifact import PolicyArtifact
from csched.export import DEFAULT_PREFIX, CompileCache, CPolicy, build_shared, write_c_header

from .backends import HeldBackend, StateLike


class CBackend(HeldBackend):
    """`select` through `csched.export.CPolicy` (`select_held` with a hysteresis margin, the
    header's own held selection); the library is cached by content hash."""

    name = "c"

    def __init__(
        self,
        artifact: PolicyArtifact,
        work_dir: str | Path | None = None,
        prefix: str = DEFAULT_PREFIX,
        opt: str = "-O2",
    ) -> None:
        """Write `<prefix>.h` and build the library in `work_dir` (default: the export cache;
        where that cannot be written, a read-only root, a temporary directory: built each time).

        Raises OperationError when no C compiler is found or the build fails.
        """
        if work_dir is None:
            with tempfile.TemporaryDirectory(prefix="csched-c-") as tmp:
                out_dir = None if CompileCache().writable() else tmp
                header = write_c_header(artifact, tmp, prefix)
                self.library = build_shared(header, prefix, out_dir=out_dir, opt=opt)
                self.policy = CPolicy(self.library, prefix)  # loaded: the file may go now
        else:
            header = write_c_header(artifact, work_dir, prefix)
            self.library = build_shared(header, prefix, out_dir=work_dir, opt=opt)
            self.policy = CPolicy(self.library, prefix)
        super().__init__(artifact)

    def select(self, state: StateLike) -> int:
        """The index (NO_INDEX for a non-finite state, which the next call starts afresh from)."""
        if self.margin:
            self.previous = self.policy.select_held(state, self.previous)
        else:  # the memoryless argmax, as fast as before
            self.previous = self.policy.select(np.asarray(state, dtype=np.float64))
        return self.previous
