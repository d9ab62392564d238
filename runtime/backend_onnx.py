"""The onnxruntime backend: the exported ONNX graph (observation map included), one thread,
sequential execution, so its latency is that of one core and does not fight the loop. A bundle's
`<prefix>_state.onnx` runs as exported (checked against the manifest); a policy file is exported
first (the training side: the onnx package)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import onnxruntime as ort

from csched.bundle import Bundle
from csched.errors import OperationError

from .backends import HeldBackend, PolicySource, StateLike, held_index


def single_thread_session(model_path: str | Path) -> ort.InferenceSession:
    """An InferenceSession on the CPU with one intra-op and one inter-op thread, sequential."""
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    try:
        return ort.InferenceSession(str(model_path), opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own unrelated exception types
        raise OperationError(f"onnxruntime cannot load {model_path}: {exc}") from None


class OnnxBackend(HeldBackend):
    """`select` by running the `index` output of the raw-state ONNX export; with a hysteresis
    margin the `logits` output, held by `csched.held_choice` (the graph has no memory)."""

    name = "onnx"

    def __init__(self, source: PolicySource, work_dir: str | Path | None = None) -> None:
        """The bundle's graph, or a policy file exported to `work_dir/<policy>.onnx` (default: a
        temporary file, removed once loaded)."""
        super().__init__(source)
        self._state = np.zeros((1, 4), np.float32)
        if isinstance(source, Bundle):
            self.session = single_thread_session(source.files["onnx_state"])
            return
        from csched.export import export_onnx

        artifact = source
        if work_dir is None:
            with tempfile.TemporaryDirectory(prefix="csched-onnx-") as tmp:
                self.session = single_thread_session(
                    export_onnx(artifact, Path(tmp) / "policy.onnx", raw_state=True)
                )
        else:
            path = Path(work_dir) / f"{artifact.name}.onnx"
            self.session = single_thread_session(export_onnx(artifact, path, raw_state=True))

    def select(self, state: StateLike) -> int:
        self._state[0] = state
        if self.margin:
            logits = self.session.run(["logits"], {"state": self._state})[0]
            self.previous = held_index(logits, self.previous, self.margin)
        else:  # the graph's own argmax, as fast as before
            self.previous = int(self.session.run(["index"], {"state": self._state})[0][0])
        return self.previous
