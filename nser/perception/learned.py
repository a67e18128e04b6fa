"""Learned perception, the paper's teacher front end: YOLO11n-seg finds the car (confidence ≥
0.75, best instance, full-resolution mask), the mask splitter separates its front from its back,
and the oriented box of the mask gives the ordered keypoints."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from nser.core.errors import DataError, check_choice
from nser.geometry.camera import Intrinsics, pixel_scale
from nser.geometry.footprint import GroundView
from nser.geometry.obb import keypoints_from_parts
from nser.perception.base import Observation, PerceptionResult
from nser.perception.oracle import MIN_CAR_PIXELS
from nser.perception.yolo import footprint_kwargs, refine_kwargs

MASK_SOURCES = ("yolo", "truth")


def _checkpoint(value: Any, key: str, experiment: str) -> str:
    if not value:
        raise DataError(
            f"perception.{key} is not set: perception=learned needs a checkpoint produced by "
            f"`python -m nser.train experiment={experiment}` (its summary.json names it); pass "
            f"perception.{key}=PATH."
        )
    if not Path(str(value)).is_file():
        raise DataError(
            f"perception.{key}={value} does not exist; produce it with `python -m nser.train experiment={experiment}`."
        )
    return str(value)


class LearnedPerception:
    """YOLO → mask splitter → ordered keypoints. With no ``segmenter`` (``perception.mask_source=
    truth``) the car mask is the twin's own, so a flight measures the splitter alone."""

    needs_rgb = True

    def __init__(
        self,
        segmenter,
        splitter,
        width: int,
        min_car_pixels: float = MIN_CAR_PIXELS,
        intr: Intrinsics | None = None,
        sized: bool = True,
    ) -> None:
        """``intr``: the frames' camera. With it and ``sized``, the segmenter weighs the car's
        size on the ground (``perception.footprint``): each frame's view is this camera, the
        gimbal of :meth:`set_gimbal` and the drone's height (``obs.pose["z"]``). A told splitter
        needs it too: it is given the car's nose on screen from the frame's yaw, the gimbal and
        the car's heading (:meth:`set_heading`); a frame where one is unknown finds no
        keypoints, so the drone hovers."""
        self.segmenter, self.splitter = segmenter, splitter
        self.min_pixels = max(4, int(round(min_car_pixels * pixel_scale(width) ** 2)))
        self._prev: np.ndarray | None = None
        self.intr, self.sized, self.pitch_down = intr, bool(sized), None
        self.nose: float | None = None
        if getattr(splitter, "told", False) and intr is None:
            raise ValueError("a splitter told the heading needs the frames' camera (intr=)")

    @property
    def told(self) -> bool:
        """Whether the splitter is told the car's heading (``model.context=told``)."""
        return bool(getattr(self.splitter, "told", False))

    def set_gimbal(self, gimbal_deg: float) -> None:
        """The gimbal's tilt below the horizon for the frames that follow."""
        self.pitch_down = math.radians(float(gimbal_deg))

    def set_heading(self, nose: float | None) -> None:
        """The car's nose heading on the ground (rad, the frames' yaw frame) a told splitter
        splits by; ``None``: each observation's ``extra["car_heading"]`` (the twin's car)."""
        self.nose = None if nose is None else float(nose)

    def _nose(self, obs: Observation, mask: np.ndarray) -> np.ndarray | None:
        """The car's nose on screen at ``mask`` for a told splitter; None where the frame's yaw,
        the gimbal or the car's heading is unknown."""
        yaw = (obs.pose or {}).get("yaw")
        nose = self.nose if self.nose is not None else obs.extra.get("car_heading")
        if yaw is None or nose is None or self.pitch_down is None:
            return None
        if not (math.isfinite(float(yaw)) and math.isfinite(float(nose))):
            return None
        from nser.data.splitter_data import NoseView

        return NoseView(self.intr, float(yaw), self.pitch_down, float(nose)).direction(mask)

    def _view(self, obs: Observation) -> GroundView | None:
        z = (obs.pose or {}).get("z")
        if not self.sized or self.intr is None or self.pitch_down is None:
            return None
        if z is None or not float(z) > 0:
            return None
        return GroundView(self.intr, self.pitch_down, float(z))

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], intr: Intrinsics) -> LearnedPerception:
        source = str(cfg.get("mask_source", "yolo"))
        check_choice("perception.mask_source", source, MASK_SOURCES)
        yolo = None
        if source == "yolo":
            yolo = _checkpoint(cfg.get("yolo_weights"), "yolo_weights", "yolo_sim")
        split = _checkpoint(cfg.get("splitter_checkpoint"), "splitter_checkpoint", "splitter_sim")
        seg = None if yolo is None else build_segmenter(yolo, cfg, intr)
        sp = build_splitter(split, cfg, (int(intr.height), int(intr.width)))
        sized = seg is not None and (cfg.get("footprint") or {}).get("area_m2") is not None
        return cls(
            seg,
            sp,
            intr.width,
            float(cfg.get("min_car_pixels", MIN_CAR_PIXELS)),
            intr,
            sized=sized,
        )

    def reset(self) -> None:
        self._prev = None
        if hasattr(self.segmenter, "reset"):
            self.segmenter.reset()

    def _mask(self, obs: Observation) -> tuple[np.ndarray | None, float]:
        if self.segmenter is not None:
            view = self._view(obs)
            seg = self.segmenter(obs.rgb, view=view) if view else self.segmenter(obs.rgb)
            return (None, 0.0) if seg is None else (seg.mask, seg.confidence)
        if obs.part is None:
            raise DataError(
                "perception.mask_source=truth takes the car mask from the twin's ground truth, "
                "which this backend does not provide; use perception.mask_source=yolo."
            )
        return obs.part > 0, 1.0

    def __call__(self, obs: Observation) -> PerceptionResult:
        if obs.rgb is None:
            raise DataError("perception=learned needs RGB frames, and the backend gave none.")
        mask, confidence = self._mask(obs)
        served = getattr(self.segmenter, "served", None)  # the tracking window's path
        if mask is None or int(mask.sum()) < self.min_pixels:
            return PerceptionResult(None, served=served)
        extra = ()
        if self.told:
            nose = self._nose(obs, mask)
            if nose is None:  # nothing places the nose: no keypoints, so the drone hovers
                return PerceptionResult(None, confidence=confidence, served=served)
            extra = (nose,)
        part = self.splitter.predict(obs.rgb, mask, *extra)
        kp = keypoints_from_parts(part, prev=self._prev)
        if kp is None:
            return PerceptionResult(None, part, confidence=confidence, served=served)
        self._prev = kp.points
        return PerceptionResult(kp.points, part, str(kp.rule.value), confidence, served)


def build_splitter(checkpoint: str, cfg: Mapping[str, Any], frame_hw: tuple[int, int]):
    """The mask splitter of a ``perception`` config under its ``runtime`` / ``precision``
    (the CPU runtimes compile for ``frame_hw`` where the splitter runs on the whole frame)."""
    from nser.perception.splitter import SplitterPredictor

    sp = SplitterPredictor(
        checkpoint, device=str(cfg.get("device", "cpu")), mode=cfg.get("splitter_mode")
    )
    return sp.set_runtime(
        str(cfg.get("runtime", "torch")), str(cfg.get("precision", "fp32")), frame_hw
    )


def build_segmenter(weights: str | None, cfg: Mapping[str, Any], intr: Intrinsics):
    """The YOLO segmenter of a ``perception`` config: full frame at ``imgsz`` under
    ``runtime`` / ``precision``, and with ``window.enabled`` the tracking window around it
    (:mod:`nser.perception.window`), the same weights at ``window.imgsz``."""
    from nser.perception.yolo import YoloSegmenter, letterbox_hw

    frame_hw = (int(intr.height), int(intr.width))
    imgsz = int(cfg.get("imgsz", 320))
    kw = {
        "conf": float(cfg.get("conf", 0.75)),
        "device": str(cfg.get("device", "cpu")),
        "runtime": str(cfg.get("runtime", "torch")),
        "precision": str(cfg.get("precision", "fp32")),
        **refine_kwargs(cfg.get("mask_refine"), str(cfg.get("device", "cpu"))),
        **footprint_kwargs(cfg.get("footprint")),
    }
    search = YoloSegmenter(weights, imgsz=imgsz, input_hw=letterbox_hw(frame_hw, imgsz), **kw)
    win = cfg.get("window") or {}
    if not win.get("enabled", False):
        return search
    from nser.perception.window import WindowedSegmenter

    w_imgsz = int(win.get("imgsz") or imgsz // 2)
    track = YoloSegmenter(weights, imgsz=w_imgsz, input_hw=(w_imgsz, w_imgsz), **kw)
    side = round(w_imgsz * max(frame_hw) / imgsz)  # the search's pixel scale
    return WindowedSegmenter(
        search, track, side, float(win.get("margin", 0.25)), int(win.get("edge_px", 2))
    )
