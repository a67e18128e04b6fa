"""The student in the loop: frame → CNN → de-normalised integer PCMD (no perception, no IBVS).

It flies under the student termination rule (|each of the last 5 commands| ≤ 1, held 3 s). In
the twin, the flight loop's oracle monitor still measures the image error for the metrics (the
paper computed the student's metrics offline the same way).

A student told the heading (``model.heading_input``) also gets the drone's yaw relative to the
car's nose: the yaw of each observation's pose against the session's car heading (the twin's
goal capture, a goal file's ``heading`` or ``goal.heading_deg``); a frame without a yaw is
hovered.

The PCMD is an integer percentage; how the student's continuous output becomes one is
``controller.quantize``: ``round`` (to the nearest integer) or ``error_feedback`` (first-order
sigma-delta: the rounding error is carried to the next command, so a 0.4 % command is sent as a
1 % command every 2–3 frames instead of never; near the goal, where the student's commands are
below 1 %, this keeps it converging instead of stopping short).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from nser.core.errors import ConfigError, DataError
from nser.data.normalization import round_pcmd
from nser.flight.types import STUDENT_TERMINATION, Decision
from nser.geometry.camera import Intrinsics
from nser.geometry.heading import heading_input
from nser.perception.base import Observation

QUANTIZERS = ("round", "error_feedback")
STUDENT_RUNTIMES = ("torch", "onnx", "openvino")  # those of nser.deploy.runtime
STUDENT_PRECISIONS = ("auto", "fp32", "bf16", "int8")
DEFAULT_QUANTIZE = "error_feedback"  # measured better near the goal (README, student section)


class StudentController:
    termination = STUDENT_TERMINATION
    needs_rgb = True

    def __init__(
        self, module: Any, quantize: str = DEFAULT_QUANTIZE, heading: float | None = None
    ) -> None:
        if quantize not in QUANTIZERS:
            raise ConfigError(
                f"controller.quantize={quantize!r} is unknown; choose one of {list(QUANTIZERS)}."
            )
        # a StudentModule (torch) or an OnnxStudent (onnxruntime): both have predict_pcmd
        self.module = module.eval() if hasattr(module, "eval") else module
        self.quantize = quantize
        self.told = bool(getattr(module, "heading_input", False))
        self.set_heading(heading)
        self._carry = np.zeros(3)

    def set_heading(self, heading: float | None) -> None:
        """The car's heading (rad, the backend's yaw frame) a student told it flies by."""
        if self.told and heading is None:
            raise ConfigError(
                "this student is told the car's heading (model.heading_input=true), and the "
                "flight has none: the twin's goal capture gives it; on a real drone give "
                "goal.heading_deg (the compass heading of the car's nose) or a goal file with "
                "'heading'."
            )
        self.car_heading = float(heading) if self.told else None

    @classmethod
    def from_config(
        cls, cfg: Mapping[str, Any], intr: Intrinsics, heading: float | None = None
    ) -> StudentController:
        ckpt = cfg.get("checkpoint")  # .ckpt (torch) or .onnx (from `python -m nser.export`)
        if not ckpt:
            raise DataError(
                "controller=student needs a checkpoint: pass ckpt=PATH (the best_checkpoint of `python -m nser.train experiment=student_pretrain_sim`, in its summary.json)."
            )
        if not Path(str(ckpt)).is_file():
            raise DataError(
                f"student checkpoint {ckpt} does not exist; train one with `python -m nser.train experiment=student_pretrain_sim`."
            )
        precision = str(cfg.get("precision", "auto"))
        quantize = str(cfg.get("quantize", DEFAULT_QUANTIZE))
        is_onnx = str(ckpt).endswith(".onnx")
        runtime = str(cfg.get("runtime", "auto"))
        if runtime == "auto":
            runtime = "onnx" if is_onnx else "torch"
        if runtime not in STUDENT_RUNTIMES or precision not in STUDENT_PRECISIONS:
            raise ConfigError(
                f"controller.runtime={runtime!r} / controller.precision={precision!r}: choose a "
                f"runtime of {['auto', *STUDENT_RUNTIMES]} and a precision of "
                f"{list(STUDENT_PRECISIONS)}."
            )
        conv = str(cfg.get("conv", "direct"))
        if conv != "direct" and runtime != "torch":
            raise ConfigError(
                f"controller.conv={conv!r} is a torch algorithm; runtime={runtime!r} computes its "
                "convolutions its own way: use controller.runtime=torch, or controller.conv=direct."
            )
        if runtime != "torch":
            from nser.deploy.onnx import OnnxStudent
            from nser.deploy.runtime import check_runtime

            # auto: an .onnx file's own precision; a .ckpt exported in fp32
            prec = None if precision == "auto" else precision
            prec = prec or (None if is_onnx else "fp32")
            check_runtime(runtime, prec or "fp32", "controller.")
            path = ckpt if is_onnx else _exported(ckpt, prec)
            return cls(OnnxStudent(path, runtime=runtime, precision=prec), quantize, heading)
        if is_onnx:
            raise ConfigError(
                f"{ckpt} is an ONNX file: run it with controller.runtime=onnx or openvino "
                "(runtime=torch needs the .ckpt checkpoint)."
            )
        if precision == "int8":
            from nser.deploy.runtime import check_runtime

            check_runtime(runtime, precision, "controller.")
        module = _load_module(ckpt, str(cfg.get("device", "cpu")))
        module.set_inference_precision(precision, conv)
        return cls(module, quantize, heading)

    def reset(self) -> None:
        self._carry = np.zeros(3)

    def __call__(self, obs: Observation) -> Decision:
        if obs.rgb is None:
            raise DataError("controller=student needs RGB frames, and the backend gave none.")
        kw: dict[str, Any] = {}
        if self.told:
            yaw = (obs.pose or {}).get("yaw")
            if yaw is None or not np.isfinite(yaw):
                self._carry = np.zeros(3)  # no yaw, no heading: hover
                return _decision(np.zeros(3, np.int64), np.zeros(3), valid=False)
            kw["heading"] = heading_input(float(yaw), self.car_heading)
        if self.quantize == "round":
            raw = np.asarray(self.module.predict_pcmd(obs.rgb, **kw), dtype=np.float64)
        else:
            raw = np.asarray(self.module.predict_pcmd(obs.rgb, rounded=False, **kw), np.float64)
        if raw.shape != (3,) or not np.all(np.isfinite(raw)):
            self._carry = np.zeros(3)  # garbage in: hover, and forget the carried error
            raw = pcmd = np.zeros(3, np.int64)
        else:
            want = raw + self._carry if self.quantize == "error_feedback" else raw
            pcmd = round_pcmd(want)
            if self.quantize == "error_feedback":
                self._carry = np.clip(want - pcmd, -0.5, 0.5)
        return _decision(pcmd, raw)


def _decision(pcmd: np.ndarray, v: np.ndarray, valid: bool = True) -> Decision:
    """A student's decision: no keypoints, no image error of its own."""
    return Decision(
        pcmd=pcmd,
        v=np.asarray(v, float),
        keypoints=None,
        error=None,
        error_norm=None,
        cond=None,
        valid=valid,
    )


def _load_module(ckpt: Any, device: str = "cpu") -> Any:
    from nser.models.student import StudentModule

    try:
        return StudentModule.load_from_checkpoint(
            str(ckpt), map_location=device, weights_only=False
        )
    except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same clear message
        raise DataError(
            f"{ckpt} is not a student checkpoint of this project ({type(exc).__name__}: {exc}); it comes from `python -m nser.train experiment=student_pretrain_sim`."
        ) from exc


def _exported(ckpt: Any, precision: str | None) -> Path:
    """A .ckpt as an fp32 ONNX file in the export cache (exported once per checkpoint)."""
    from nser.deploy.onnx import export_student_onnx
    from nser.deploy.runtime import cache_dir, file_key

    if precision == "int8":
        raise ConfigError(
            "controller.precision=int8 needs a quantised ONNX file, calibrated on twin frames: "
            f"`python -m nser.export ckpt={ckpt} export.precision=int8`, then fly it with "
            "ckpt=<that file>."
        )
    path = cache_dir() / f"student-{file_key(ckpt)}.onnx"
    if not path.is_file():
        export_student_onnx(_load_module(ckpt), path)
    return path


def load_student(ckpt: Any) -> Any:
    """A student checkpoint as a StudentModule in eval mode, or a clear error."""
    return StudentController.from_config({"checkpoint": ckpt, "runtime": "torch"}, None).module


class TargetVisibility:
    """The student's lost-target watch off the twin: is the car in view?

    The student has no perception of its own, so on a real drone the backend asks this every
    ``backend.visibility_every_s``: the YOLO segmenter of the teacher's perception finds the car
    and its mask must be large enough (the same test :class:`~nser.perception.learned.
    LearnedPerception` starts with). The splitter and the keypoints are not needed for it, so the
    watch costs one YOLO call.
    """

    needs_rgb = True

    def __init__(self, segmenter: Any, width: int, min_car_pixels: float | None = None) -> None:
        from nser.geometry.camera import pixel_scale
        from nser.perception.oracle import MIN_CAR_PIXELS

        px = MIN_CAR_PIXELS if min_car_pixels is None else float(min_car_pixels)
        self.segmenter = segmenter
        self.min_pixels = max(4, int(round(px * pixel_scale(width) ** 2)))

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], intr: Intrinsics) -> TargetVisibility:
        """From ``perception`` (perception=learned): only ``perception.yolo_weights`` is needed."""
        from nser.perception.learned import _checkpoint, build_segmenter

        weights = _checkpoint(cfg.get("yolo_weights"), "yolo_weights", "yolo_sim")
        # no tracking window: the watch runs every few seconds, not on consecutive frames
        seg = build_segmenter(weights, {**cfg, "window": {"enabled": False}}, intr)
        return cls(seg, intr.width, cfg.get("min_car_pixels"))

    def reset(self) -> None:
        pass

    def __call__(self, obs: Observation) -> bool:
        if obs.rgb is None:
            raise DataError(
                "the target-visibility watch needs RGB frames, and the backend gave none."
            )
        seg = self.segmenter(obs.rgb)
        return seg is not None and int(np.asarray(seg.mask).sum()) >= self.min_pixels
