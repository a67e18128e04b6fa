"""The student as ONNX: export from a checkpoint, quantise it to int8, run it on the CPU.

The graph is the network alone (a normalised 3×224×224 RGB batch → tanh outputs in [−1, 1]),
with a dynamic batch axis. What the network does not contain — the input size, the ImageNet
statistics and the label bounds that map outputs back to integer PCMD — is stored in the
model's metadata (``metadata_props``), so an ``.onnx`` file flies by itself:
:class:`OnnxStudent` reads it back and reproduces ``StudentModule.predict_pcmd`` exactly, under onnxruntime or OpenVINO (:mod:`nser.deploy.runtime`). An int8 file
(:func:`quantize_student_int8`, calibrated on twin frames) says so in its metadata.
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
from nser.deploy.runtime import CpuNet, onnx_metadata, quantize_int8, require_onnx

OPSET = 18
INPUT_NAME = "image"
OUTPUT_NAME = "command"
META_KEY = "nser"


def export_student_onnx(module: Any, path: str | os.PathLike, opset: int = OPSET) -> Path:
    """Write a :class:`~nser.models.student.StudentModule` to ``path`` (atomic: a temporary
    file is renamed into place), with its bounds and input size in the metadata."""
    if getattr(module, "heading_input", False):
        raise ConfigError(
            "a student told the car's heading (model.heading_input=true) has two inputs, and "
            "the ONNX export takes the image alone: run it under torch (controller.runtime=torch)."
        )
    require_onnx()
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
    """An exported student on the CPU: ``predict_pcmd(rgb)`` like the torch module.

    ``runtime``: ``onnx`` (onnxruntime) or ``openvino``; ``precision``: ``fp32``, ``bf16``
    (OpenVINO on a native-bf16 CPU) or None, the file's own (``int8`` for a quantised file).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        threads: int | None = None,
        runtime: str = "onnx",
        precision: str | None = None,
    ) -> None:
        require_onnx()
        self.path = Path(path)
        if not self.path.is_file():
            raise DataError(
                f"ONNX student {self.path} does not exist; write one with "
                "`python -m nser.export ckpt=PATH/best.ckpt`."
            )
        raw = onnx_metadata(self.path).get(META_KEY)
        if raw is None:
            raise DataError(
                f"{self.path} has no '{META_KEY}' metadata (bounds, input size): it was not "
                "written by `python -m nser.export`; export the student checkpoint again."
            )
        self.meta = json.loads(raw)
        file_precision = str(self.meta.get("precision", "fp32"))
        if precision in (None, "auto"):
            precision = file_precision
        if file_precision == "int8" and precision != "int8":
            raise DataError(
                f"{self.path} is an int8 (quantised) student; it runs at precision=int8 only."
            )
        if precision == "int8" and file_precision != "int8":
            raise DataError(
                f"{self.path} is an fp32 student: precision=int8 needs a quantised file, from "
                "`python -m nser.export ckpt=PATH export.precision=int8`."
            )
        from nser.data.student_data import IMAGENET_MEAN, IMAGENET_STD

        # OpenVINO normalises the uint8 frame inside its graph (one numpy pass less a frame);
        # forward() on normalised batches then compiles the plain graph when first called
        rgb_input = (np.ravel(IMAGENET_MEAN).tolist(), np.ravel(IMAGENET_STD).tolist())
        self.net = CpuNet(self.path, runtime, precision, threads, rgb_input=rgb_input)
        self._plain: CpuNet | None = None if self.net.takes_rgb else self.net
        self._threads = threads
        self.runtime, self.precision = runtime, precision
        self.image_size = int(self.meta["image_size"])
        self.bounds = CommandBounds.from_dict(self.meta["bounds"])

    def forward(self, x: np.ndarray) -> np.ndarray:
        """Normalised NCHW float32 batch → tanh outputs (N, 3)."""
        if self._plain is None:
            self._plain = CpuNet(self.path, self.runtime, self.precision, self._threads)
        return self._plain.run(x)

    def predict_pcmd(self, rgb: np.ndarray, rounded: bool = True) -> np.ndarray:
        """One RGB uint8 frame → integer PCMD (roll, pitch, yaw), as ``StudentModule`` does
        (``rounded=False``: the de-normalised command before rounding, float)."""
        from nser.data.student_data import preprocess, resize_rgb

        if self.net.takes_rgb:
            y = self.net.run(resize_rgb(rgb, self.image_size)[None])[0]
        else:
            y = self.forward(preprocess(rgb, self.image_size).numpy()[None])[0]
        return to_pcmd(y, self.bounds) if rounded else denormalize(y, self.bounds)


def quantize_student_int8(
    fp32_onnx: str | os.PathLike, dst: str | os.PathLike, frames: list[np.ndarray]
) -> Path:
    """An exported student quantised to int8 (static, QDQ), calibrated on RGB ``frames`` (twin
    frames of the flights it will fly: the activations' ranges come from them)."""
    from nser.data.student_data import preprocess

    meta = json.loads(onnx_metadata(fp32_onnx)[META_KEY])
    size = int(meta["image_size"])
    feeds = [{INPUT_NAME: preprocess(f, size).numpy()[None]} for f in frames]
    path = quantize_int8(fp32_onnx, dst, feeds)
    import onnx

    model = onnx.load(str(path))
    for p in model.metadata_props:
        if p.key == META_KEY:
            p.value = json.dumps({**meta, "precision": "int8", "calibration_frames": len(frames)})
    atomic_write_bytes(path, model.SerializeToString())
    return path
