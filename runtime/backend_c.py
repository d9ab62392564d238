"""The C backend: the exported header compiled to a host shared library, called through ctypes.

From a bundle it loads the bundle's library (checked against the manifest; no compiler, float or
int8 as exported); from a policy file it generates and builds the header with the export
package's own generator, so the runtime runs exactly the C a microcontroller would. States are
rounded to float32 as on the target.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from csched.bundle import Bundle
from csched.errors import OperationError
from csched.export.cgen import DEFAULT_PREFIX
from csched.export.cpolicy import CPolicy

from .backends import HeldBackend, PolicySource, StateLike


def _built_library(source: PolicySource, work_dir: Path | None, prefix: str, opt: str) -> Path:
    """Generate `<prefix>.h` for a policy file and build it (the training side: jinja2, gcc)."""
    from csched.export import build_shared, write_c_header

    if work_dir is None:
        with tempfile.TemporaryDirectory(prefix="csched-c-") as tmp:
            return build_shared(write_c_header(source, tmp, prefix), prefix, opt=opt)  # type: ignore[arg-type]
    header = write_c_header(source, work_dir, prefix)  # type: ignore[arg-type]
    return build_shared(header, prefix, out_dir=work_dir, opt=opt)


class CBackend(HeldBackend):
    """`select` through `csched.export.CPolicy` (`select_held` with a hysteresis margin, the
    header's own held selection); a policy file's library is cached by content hash."""

    name = "c"

    def __init__(
        self,
        source: PolicySource,
        work_dir: str | Path | None = None,
        prefix: str = DEFAULT_PREFIX,
        opt: str = "-O2",
    ) -> None:
        """Load the bundle's library, or write `<prefix>.h` for a policy file and build the
        library in `work_dir` (default: the export cache).

        Raises OperationError when no C compiler is found, the build fails, or the library's
        compiled-in margin is not the source's.
        """
        if isinstance(source, Bundle):
            lib, prefix = source.files["library"], source.prefix
        else:
            lib = _built_library(source, None if work_dir is None else Path(work_dir), prefix, opt)
        self.library = lib
        self.policy = CPolicy(lib, prefix)
        super().__init__(source)
        if np.float32(self.policy.hysteresis) != np.float32(self.margin):
            raise OperationError(
                f"{lib}: holds by a margin of {self.policy.hysteresis:g}, the policy by "
                f"{self.margin:g}; export it again"
            )

    def select(self, state: StateLike) -> int:
        """The index (NO_INDEX for a non-finite state, which the next call starts afresh from)."""
        if self.margin:
            self.previous = self.policy.select_held(state, self.previous)
        else:  # the memoryless argmax, as fast as before
            self.previous = self.policy.select(np.asarray(state, dtype=np.float64))
        return self.previous
