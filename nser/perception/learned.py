"""Learned perception, the paper's teacher front end: YOLO11n-seg finds the car (confidence ≥
0.75, best instance, full-resolution mask), the mask splitter separates its front from its back,
and the oriented box of the mask gives the ordered keypoints."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from nser.core.errors import DataError
from nser.geometry.camera import Intrinsics, pixel_scale
from nser.geometry.obb import keypoints_from_parts
from nser.perception.base import Observation, PerceptionResult
from nser.perception.oracle import MIN_CAR_PIXELS
from nser.perception.yolo import refine_kwargs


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
    needs_rgb = True

    def __init__(
        self, segmenter, splitter, width: int, min_car_pixels: float = MIN_CAR_PIXELS
    ) -> None:
        self.segmenter, self.splitter = segmenter, splitter
        self.min_pixels = max(4, int(round(min_car_pixels * pixel_scale(width) ** 2)))
        self._prev: np.ndarray | None = None

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], intr: Intrinsics) -> LearnedPerception:
        from nser.perception.splitter import SplitterPredictor
        from nser.perception.yolo import YoloSegmenter

        yolo = _checkpoint(cfg.get("yolo_weights"), "yolo_weights", "yolo_sim")
        split = _checkpoint(cfg.get("splitter_checkpoint"), "splitter_checkpoint", "splitter_sim")
        device = str(cfg.get("device", "cpu"))
        seg = YoloSegmenter(
            yolo,
            imgsz=int(cfg.get("imgsz", 320)),
            conf=float(cfg.get("conf", 0.75)),
            device=device,
            **refine_kwargs(cfg.get("mask_refine")),
        )
        sp = SplitterPredictor(split, device=device, mode=cfg.get("splitter_mode"))
        return cls(seg, sp, intr.width, float(cfg.get("min_car_pixels", MIN_CAR_PIXELS)))

    def reset(self) -> None:
        self._prev = None

    def __call__(self, obs: Observation) -> PerceptionResult:
        if obs.rgb is None:
            raise DataError("perception=learned needs RGB frames, and the backend gave none.")
        seg = self.segmenter(obs.rgb)
        if seg is None or int(seg.mask.sum()) < self.min_pixels:
            return PerceptionResult(None)
        part = self.splitter.predict(obs.rgb, seg.mask)
        kp = keypoints_from_parts(part, prev=self._prev)
        if kp is None:
            return PerceptionResult(None, part, confidence=seg.confidence)
        self._prev = kp.points
        return PerceptionResult(kp.points, part, str(kp.rule.value), seg.confidence)
