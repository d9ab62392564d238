"""A compiled policy library called through ctypes: batches run in one C loop, single states reuse
one buffer. This is how Python proves the C matches and how csched.runtime runs the C backend."""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from csched.errors import InputError, OperationError
from csched.schedulers import HeldMemory

from .cgen import DEFAULT_PREFIX, check_prefix


def _f32(a: np.ndarray, cols: int, what: str) -> np.ndarray:
    arr = np.ascontiguousarray(a, dtype=np.float32)
    if arr.ndim != 2 or arr.shape[1] != cols:
        raise InputError(f"{what} must have shape (N, {cols}), got {np.shape(a)}")
    return arr


_F = ctypes.POINTER(ctypes.c_float)
_I64 = ctypes.POINTER(ctypes.c_int64)
_INT32 = (-(2**31), 2**31 - 1)


def _index32(index: int) -> int:
    """An index for an int32_t parameter; one outside int32_t is no controller (-1), as in C."""
    value = int(index)
    return value if _INT32[0] <= value <= _INT32[1] else -1


def _ptr(a: np.ndarray, kind: Any) -> Any:
    return a.ctypes.data_as(kind)


class CPolicy:
    """The compiled header, called through ctypes; states are rounded to float32 like on a target.

    Single-state calls reuse one buffer: give each thread its own CPolicy.
    """

    def __init__(self, lib_path: str | Path, prefix: str = DEFAULT_PREFIX) -> None:
        self.prefix = check_prefix(prefix)
        self.path = Path(lib_path)
        try:
            self.lib = ctypes.CDLL(str(self.path))
        except OSError as exc:
            raise OperationError(f"cannot load {self.path}: {exc}") from exc
        if not hasattr(self.lib, f"{self.prefix}_ffi_n_out"):
            raise OperationError(
                f"{self.path} holds no csched policy with prefix {self.prefix!r} "
                "(build it with build_shared(header, prefix))"
            )
        self.is_force = not hasattr(self.lib, f"{self.prefix}_ffi_select")
        self.n_out = int(self._fn("n_out", ctypes.c_int32)())
        self.hysteresis = float(self._fn("hysteresis", ctypes.c_float)())  # <P>_HYSTERESIS
        self.fused = bool(self._fn("fused", ctypes.c_int32)())  # <P>_FUSED of this build
        self._state = np.zeros(4, np.float32)
        self._state_ptr = _ptr(self._state, _F)
        self._u = ctypes.c_float()
        self._select1 = None if self.is_force else self._fn("select", ctypes.c_int32, _F)
        self._select_held1 = (
            None if self.is_force else self._fn("select_held", ctypes.c_int32, _F, ctypes.c_int32)
        )
        self._step1 = self._fn("step", ctypes.c_int32, _F, _F)
        self._step_held1 = self._fn("step_held", ctypes.c_int32, _F, ctypes.c_int32, _F)
        self._force1 = self._fn("force", ctypes.c_float, ctypes.c_int32, _F)

    def _load(self, state: np.ndarray) -> Any:
        """Copy one state into the reusable float[4] buffer (cheap single-state calls)."""
        values = np.asarray(state, dtype=np.float64).ravel()
        if values.shape != (4,):
            raise InputError(
                f"a state has 4 values (x, dx, theta, dtheta), got shape {np.shape(state)}"
            )
        self._state[:] = values
        return self._state_ptr

    def _fn(self, name: str, restype: object, *argtypes: object) -> Callable[..., Any]:
        fn = getattr(self.lib, f"{self.prefix}_ffi_{name}")
        fn.restype = restype
        fn.argtypes = argtypes
        return fn

    def _map(self, name: str, rows: np.ndarray, shape: tuple[int, ...], dtype: type) -> np.ndarray:
        """One C loop `<prefix>_ffi_<name>(rows, n, out)` into a new (n, *shape) array."""
        out = np.empty((rows.shape[0], *shape), dtype)
        kind = _I64 if dtype is np.int64 else _F
        self._fn(name, None, _F, ctypes.c_int64, kind)(
            _ptr(rows, _F), rows.shape[0], _ptr(out, kind)
        )
        return out

    def select(self, state: np.ndarray) -> int:
        """The controller index for one state (x, dx, theta, dtheta); -1 if it holds NaN or inf."""
        if self._select1 is None:
            raise InputError("a force policy selects no controller; use step or policy_force_batch")
        return int(self._select1(self._load(state)))

    def select_batch(self, states: np.ndarray) -> np.ndarray:
        """Indices (N,) int64 for states (N, 4), one C loop."""
        if self.is_force:
            raise InputError("a force policy selects no controller; use policy_force_batch")
        return self._map("select_batch", _f32(states, 4, "states"), (), np.int64)

    def select_held(self, state: np.ndarray, previous: int) -> int:
        """Held selection for one state: the argmax, or `previous` (the index this returned last
        period, -1 at the start) while the best logit beats its own by less than the margin."""
        if self._select_held1 is None:
            raise InputError("a force policy selects no controller; use step or policy_force_batch")
        return int(self._select_held1(self._load(state), _index32(previous)))

    def select_held_batch(self, states: np.ndarray, previous: np.ndarray | int) -> np.ndarray:
        """Held indices (N,) int64 for states (N, 4), each row with its own previous index
        (`previous` (N,) or one for all); one C loop, no memory between rows."""
        if self.is_force:
            raise InputError("a force policy selects no controller; use policy_force_batch")
        s = _f32(states, 4, "states")
        prev = self._previous(previous, len(s))
        out = np.empty(len(s), np.int64)
        self._fn("select_held_batch", None, _F, _I64, ctypes.c_int64, _I64)(
            _ptr(s, _F), _ptr(prev, _I64), len(s), _ptr(out, _I64)
        )
        return out

    @staticmethod
    def _previous(previous: np.ndarray | int, n: int) -> np.ndarray:
        prev = np.asarray(previous)
        if prev.ndim > 1 or (prev.ndim == 1 and len(prev) != n):
            raise InputError(f"previous must be one index or {n} of them, got shape {prev.shape}")
        if not np.issubdtype(prev.dtype, np.integer):
            raise InputError(f"previous must hold integer indices, got {prev.dtype}")
        return np.ascontiguousarray(np.broadcast_to(prev, (n,)), dtype=np.int64)

    def observe_batch(self, states: np.ndarray) -> np.ndarray:
        """The C observation map, (N, 5) float32."""
        return self._map("observe_batch", _f32(states, 4, "states"), (5,), np.float32)

    def logits_batch(self, obs: np.ndarray) -> np.ndarray:
        """Network outputs (N, n_out) float32 for observations (N, 5)."""
        return self._map("logits_batch", _f32(obs, 5, "obs"), (self.n_out,), np.float32)

    def force(self, index: int, state: np.ndarray) -> float:
        """Force of controller `index` at one state, clipped; 0.0 for an invalid index or state."""
        return float(self._force1(int(index), self._load(state)))

    def force_batch(self, index: np.ndarray, states: np.ndarray) -> np.ndarray:
        """Forces (N,) float32 of controllers `index` (N,) at states (N, 4)."""
        s = _f32(states, 4, "states")
        idx = np.ascontiguousarray(np.broadcast_to(index, (s.shape[0],)), dtype=np.int64)
        out = np.empty(s.shape[0], np.float32)
        self._fn("force_batch", None, _I64, _F, ctypes.c_int64, _F)(
            _ptr(idx, _I64), _ptr(s, _F), s.shape[0], _ptr(out, _F)
        )
        return out

    def policy_force_batch(self, states: np.ndarray) -> np.ndarray:
        """A force policy's own forces (N,) float32."""
        if not self.is_force:
            raise InputError("an index policy has no own force; use step or force_batch")
        return self._map("policy_force_batch", _f32(states, 4, "states"), (), np.float32)

    def step(self, state: np.ndarray) -> tuple[int, float]:
        """One control period: (index, force); index -1 for a force policy or a NaN/inf state."""
        index = self._step1(self._load(state), ctypes.byref(self._u))
        return int(index), float(self._u.value)

    def step_batch(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(indices (N,) int64, forces (N,) float32) for states (N, 4)."""
        s = _f32(states, 4, "states")
        idx = np.empty(s.shape[0], np.int64)
        u = np.empty(s.shape[0], np.float32)
        self._fn("step_batch", None, _F, ctypes.c_int64, _I64, _F)(
            _ptr(s, _F), s.shape[0], _ptr(idx, _I64), _ptr(u, _F)
        )
        return idx, u

    def step_held(self, state: np.ndarray, previous: int) -> tuple[int, float]:
        """One control period with held selection: (index, force); pass the index it returned
        last period as `previous` (-1 at the start)."""
        index = self._step_held1(self._load(state), _index32(previous), ctypes.byref(self._u))
        return int(index), float(self._u.value)

    def step_held_batch(
        self, states: np.ndarray, previous: np.ndarray | int
    ) -> tuple[np.ndarray, np.ndarray]:
        """(indices (N,) int64, forces (N,) float32): `step_held` on each row with its own
        previous index."""
        s = _f32(states, 4, "states")
        prev = self._previous(previous, len(s))
        idx = np.empty(len(s), np.int64)
        u = np.empty(len(s), np.float32)
        self._fn("step_held_batch", None, _F, _I64, ctypes.c_int64, _I64, _F)(
            _ptr(s, _F), _ptr(prev, _I64), len(s), _ptr(idx, _I64), _ptr(u, _F)
        )
        return idx, u

    def bench_ns(self, states: np.ndarray, reps: int = 20) -> float:
        """Nanoseconds per policy call (select, or policy_force), timed inside C."""
        s = _f32(states, 4, "states")
        fn = self._fn("bench", ctypes.c_double, _F, ctypes.c_int64, ctypes.c_int64)
        return float(fn(_ptr(s, _F), s.shape[0], int(reps)))


class CScheduler:
    """A compiled policy as a csched scheduler, so `c.rollout` runs the C itself in the loop.

    With a header margin (`<P>_HYSTERESIS` > 0) it holds as a firmware does: each episode's
    next call gets the index `select_held` returned last; `reset()` starts new episodes.
    """

    def __init__(self, c_policy: CPolicy, name: str = "c") -> None:
        self.c_policy = c_policy
        self.name = name
        self.action_kind = "force" if c_policy.is_force else "index"
        self.memory = HeldMemory()

    def reset(self) -> None:
        self.memory.reset()

    def __call__(self, states: np.ndarray) -> np.ndarray:
        if self.c_policy.is_force:
            return self.c_policy.policy_force_batch(states).astype(np.float64)
        if not self.c_policy.hysteresis:
            return self.c_policy.select_batch(states)
        previous = self.memory.last(len(states))
        return self.memory.keep(self.c_policy.select_held_batch(states, previous))
