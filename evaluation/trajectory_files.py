"""Full trajectories written to disk chunk by chunk (`csched-eval --keep-trajectories`).

One directory per scheduler with one `.npy` file per field of `c.Trajectory`, plus the ICs:
`ics.npy` (N, 4), `states.npy` (N, K+1, 4), `indices.npy` (N, K) int8 (-1 for force policies
and after a failure), `forces.npy` (N, K), `length.npy` (N,), `failed.npy` (N,). Each file's
header is written for all N rows first and the chunks are appended, so memory stays flat
however many episodes there are; `np.load(path, mmap_mode="r")` reads them without loading
them whole. The directory appears under its final name only once complete.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from types import TracebackType
from typing import IO

import numpy as np

import csched as c
from csched.errors import ConfigError, DiskFullError, OperationError
from csched.iofiles import is_disk_full


def field_layout(n: int, steps: int) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Trajectory field -> (array shape, dtype) for `n` episodes of `steps` control steps."""
    return {
        "states": ((n, steps + 1, 4), np.dtype(np.float64)),
        "indices": ((n, steps), np.dtype(np.int8)),
        "forces": ((n, steps), np.dtype(np.float64)),
        "length": ((n,), np.dtype(np.int64)),
        "failed": ((n,), np.dtype(np.bool_)),
    }


class TrajectoryWriter:
    """Append the chunks of one scheduler's `n` episodes of `steps` control steps to `directory`.

    Use as a context manager and pass `write` as `evaluate_scheduler(on_chunk=...)`; an error
    inside the block removes the partial files and leaves an earlier directory untouched.
    """

    def __init__(self, directory: str | Path, ics: np.ndarray, steps: int) -> None:
        self.directory = Path(directory)
        self.n, self.steps = len(ics), steps
        self.rows = 0
        parent = self.directory.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self._tmp = Path(
                tempfile.mkdtemp(prefix=f".{self.directory.name}.", suffix=".tmp", dir=parent)
            )
            os.chmod(self._tmp, 0o755)  # mkdtemp's 0700 would hide the results from others
        except OSError as exc:
            raise ConfigError(f"cannot write to {parent}: {exc.strerror}") from exc
        self._layout = field_layout(self.n, steps)
        self._files: dict[str, IO[bytes]] = {}
        try:
            np.save(self._tmp / "ics.npy", np.asarray(ics, dtype=np.float64))
            for name, (shape, dtype) in self._layout.items():
                fh = (self._tmp / f"{name}.npy").open("wb")
                self._files[name] = fh
                header = {
                    "descr": np.lib.format.dtype_to_descr(dtype),
                    "fortran_order": False,
                    "shape": shape,
                }
                np.lib.format.write_array_header_2_0(fh, header)
        except OSError as exc:
            for opened in self._files.values():
                opened.close()
            shutil.rmtree(self._tmp, ignore_errors=True)
            if is_disk_full(exc):
                raise DiskFullError(self.directory) from None
            raise OperationError(f"{self.directory}: cannot write ({exc.strerror})") from exc

    def write(self, start: int, traj: c.Trajectory) -> None:
        """Append the episodes of one chunk (rows must arrive in order)."""
        if start != self.rows:
            raise ConfigError(f"trajectory rows out of order: got {start}, expected {self.rows}")
        if traj.indices.shape[1] != self.steps:
            raise ConfigError(f"{traj.indices.shape[1]} steps per episode, expected {self.steps}")
        try:
            for name, (_, dtype) in self._layout.items():
                data = np.ascontiguousarray(getattr(traj, name), dtype=dtype)
                self._files[name].write(data.data)
        except OSError as exc:
            shutil.rmtree(self._tmp, ignore_errors=True)
            if is_disk_full(exc):
                raise DiskFullError(self.directory) from None
            raise OperationError(f"{self.directory}: cannot write ({exc.strerror})") from exc
        self.rows += traj.n

    def __enter__(self) -> TrajectoryWriter:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        for fh in self._files.values():
            fh.close()
        if kind is None and self.rows != self.n:
            shutil.rmtree(self._tmp, ignore_errors=True)
            raise OperationError(f"{self.rows} of {self.n} episodes written to {self.directory}")
        if kind is not None:  # the exception goes on; the partial files go
            shutil.rmtree(self._tmp, ignore_errors=True)
            return
        old = self.directory.with_name(f".{self.directory.name}.old")
        if self.directory.exists():
            shutil.rmtree(old, ignore_errors=True)
            os.replace(self.directory, old)
        os.replace(self._tmp, self.directory)
        shutil.rmtree(old, ignore_errors=True)
