"""``python -m nser.export ckpt=PATH [export.precision=int8]``: write a student checkpoint as
ONNX (and, with ``int8``, its static int8 quantisation calibrated on twin frames) and check it.

The check runs the exported graph with onnxruntime and the checkpoint with torch on the same
random inputs and reports the largest difference (``max_abs_error`` in ``summary.json``); above
``export.tolerance`` the job fails instead of leaving a model that flies differently.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from nser.app.job import cli
from nser.core.errors import ConfigError, DataError, check_choice
from nser.flight.student_controller import load_student


def compare(module: Any, onnx_student: Any, n: int = 4, seed: int = 0) -> float:
    """Largest |torch − onnxruntime| over ``n`` random normalised inputs (one batch)."""
    import torch

    size = int(module.hparams.image_size)
    x = np.random.default_rng(seed).standard_normal((n, 3, size, size)).astype(np.float32)
    with torch.inference_mode():
        ref = module.net.eval()(torch.from_numpy(x)).numpy()
    return float(np.abs(onnx_student.forward(x) - ref).max())


def run(cfg: DictConfig, out: Path) -> dict:
    from nser.deploy.onnx import OnnxStudent, export_student_onnx

    e = cfg.export
    check_choice("export.format", str(e.format), ("onnx",))
    precision = str(e.get("precision", "fp32"))
    check_choice("export.precision", precision, ("fp32", "int8"))
    if not cfg.ckpt:
        raise ConfigError(
            "ckpt is not set: pass ckpt=PATH to a student checkpoint (the best_checkpoint in the "
            "summary.json of `python -m nser.train experiment=student_pretrain_sim`)."
        )
    module = load_student(cfg.ckpt)
    target = Path(e.output) if e.output else Path(str(cfg.ckpt)).with_suffix(".onnx")
    path = export_student_onnx(module, target, opset=int(e.opset))
    result: dict[str, Any] = {
        "onnx": str(path),
        "checkpoint": str(cfg.ckpt),
        "arch": str(module.hparams.arch),
        "bytes": path.stat().st_size,
    }
    if e.check:
        err = compare(module, OnnxStudent(path))
        result["max_abs_error"] = err
        if not err <= float(e.tolerance):
            raise DataError(
                f"the ONNX model {path} differs from its checkpoint by {err:.2e} "
                f"(> export.tolerance={e.tolerance}); do not deploy it."
            )
    if precision == "int8":
        result.update(_int8(cfg, module, path))
    return result


def _int8(cfg: DictConfig, module: Any, fp32: Path) -> dict[str, Any]:
    """The exported student quantised to int8 next to it (``<name>.int8.onnx``), calibrated on
    twin frames and checked against torch on other twin frames."""
    from nser.app.job import to_container
    from nser.app.perf import calibration_frames
    from nser.deploy.onnx import OnnxStudent, quantize_student_int8

    e = cfg.export
    frames = calibration_frames(
        to_container(cfg.sim),
        to_container(cfg.camera),
        float(cfg.drone.altitude),
        float(e.gimbal_deg),
        str(e.calibration_quality),
        n=int(e.calibration_frames) + 8,
    )
    calib, held = frames[:-8], frames[-8:]
    path = quantize_student_int8(fp32, fp32.with_suffix(".int8.onnx"), calib)
    err = int8_error(module, OnnxStudent(path), held)
    if e.check and not err <= float(e.int8_tolerance):
        raise DataError(
            f"the int8 model {path} differs from its checkpoint by {err:.3f} on twin frames "
            f"(> export.int8_tolerance={e.int8_tolerance}); calibrate on more frames."
        )
    return {"int8_onnx": str(path), "int8_max_abs_error": err, "calibration_frames": len(calib)}


def int8_error(module: Any, student: Any, frames: list[np.ndarray]) -> float:
    """Largest |torch − runtime| of the network's outputs (tanh units) over RGB frames."""
    import torch

    from nser.data.student_data import preprocess

    size = int(module.hparams.image_size)
    x = np.stack([preprocess(f, size).numpy() for f in frames])
    with torch.inference_mode():
        ref = module.net.eval()(torch.from_numpy(x)).numpy()
    return float(np.abs(student.forward(x) - ref).max())


def main() -> Any:
    return cli("export", run)


if __name__ == "__main__":
    main()
