"""The student as ONNX: export from a checkpoint, run it with onnxruntime.

The graph is the network alone (a normalised 3×224×224 RGB batch → tanh outputs in [−1, 1]),
with a dynamic batch axis. What the network does not contain — the input size, the ImageNet
statistics and the label bounds that map outputs back to integer PCMD — is stored in the
model's metadata (``metadata_props``), so an ``.onnx`` file flies by itself:
:class:`OnnxStudent` reads it back and reproduces ``StudentModule.predict_pcmd`` exactly.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from nser.core.errors import ConfigError, DataError
from nser.core.io import atomic_write_bytes
from nser.data.normalization import CommandBounds, denormalize, to_pcmd

OPSET = 18
INPUT_NAME = "image"
OUTPUT_NAME = "command"
META_KEY = "nser"


def _require_onnx() -> None:
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError as exc:
        raise ConfigError(
            f"the ONNX student needs the packages onnx, onnxscript and onnxruntime ({exc}), "
            'which the `onnx` extra brings: `pip install -e ".[onnx]"` (`.[dev]` includes it). '
            "They cannot go into the drone environment (parrot-olympe pins protobuf 3.19.4): "
            "fly a .ckpt checkpoint there."
        ) from exc


def export_student_onnx(module: Any, path: str | os.PathLike, opset: int = OPSET) -> Path:
    """Write a :class:`~nser.models.student.StudentModule` to ``path`` (atomic: a temporary
    file is renamed into place), with its bounds and input size in the metadata."""
    _require_onnx()
    import onnx
    import torch

    path = Path(path)
    # a contiguous fp32 copy: a module prepared for bf16 / channels-last inference keeps its layout
    net = copy.deepcopy(module.net).eval().cpu().to(memory_format=torch.contiguous_format)
    size = int(module.hparams.image_size)
    x = torch.zeros(1, 3, size, size)
    meta = {
        "arch": str(module.hparams.arch),
        "image_size": size,
        "bounds": module.bounds.to_dict(),
        "axes": ["roll", "pitch", "yaw"],
        "input": "RGB, resized to image_size², /255, ImageNet mean/std, NCHW float32",
        "output": "tanh outputs in [-1, 1]; PCMD = round(lo + (y + 1) / 2 · (hi − lo))",
    }
    for name in ("onnx_ir", "onnxscript", "torch.onnx"):
        logging.getLogger(name).setLevel(logging.WARNING)
    with contextlib.redirect_stdout(io.StringIO()):  # the exporter prints its progress
        program = torch.onnx.export(
            net,
            (x,),
            input_names=[INPUT_NAME],
            output_names=[OUTPUT_NAME],
            opset_version=opset,
            dynamo=True,
            dynamic_shapes={"x": {0: torch.export.Dim("batch")}},
            verbose=False,
        )
    model = program.model_proto
    entry = model.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps(meta)
    onnx.checker.check_model(model)
    atomic_write_bytes(path, model.SerializeToString())
    return path


class OnnxStudent:
    """An exported student under onnxruntime: ``predict_pcmd(rgb)`` like the torch module."""

    def __init__(self, path: str | os.PathLike, threads: int | None = None) -> None:
        _require_onnx()
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise DataError(
                f"ONNX student {self.path} does not exist; write one with "
                "`python -m nser.export ckpt=PATH/best.ckpt`."
            )
        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = int(threads)
        try:
            self.session = ort.InferenceSession(
                str(self.path), opts, providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # noqa: BLE001 - onnxruntime raises its own exception types
            raise DataError(f"{self.path} is not a readable ONNX model ({exc}).") from exc
        raw = self.session.get_modelmeta().custom_metadata_map.get(META_KEY)
        if raw is None:
            raise DataError(
                f"{self.path} has no '{META_KEY}' metadata (bounds, input size): it was not "
                "written by `python -m nser.export`; export the student checkpoint again."
            )
        self.meta = json.loads(raw)
        self.image_size = int(self.meta["image_size"])
        self.bounds = CommandBounds.from_dict(self.meta["bounds"])
        self.input_name = self.session.get_inputs()[0].name

    def forward(self, x: np.ndarray) -> np.ndarray:
        """Normalised NCHW float32 batch → tanh outputs (N, 3)."""
        return self.session.run(None, {self.input_name: np.ascontiguousarray(x, np.float32)})[0]

    def predict_pcmd(self, rgb: np.ndarray, rounded: bool = True) -> np.ndarray:
        """One RGB uint8 frame → integer PCMD (roll, pitch, yaw), as ``StudentModule`` does
        (``rounded=False``: the de-normalised command before rounding, float)."""
        from nser.data.student_data import preprocess

        x = preprocess(rgb, self.image_size).numpy()[None]
        y = self.forward(x)[0]
        return to_pcmd(y, self.bounds) if rounded else denormalize(y, self.bounds)
