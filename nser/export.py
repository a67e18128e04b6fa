"""``python -m nser.export ckpt=PATH``: write a student checkpoint as ONNX and check it.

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
    return result


def main() -> Any:
    return cli("export", run)


if __name__ == "__main__":
    main()
