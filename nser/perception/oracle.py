"""Oracle perception: the twin's exact part map → oriented box → ordered keypoints.

Proves the control loop before learned perception exists, and serves as the monitor that
measures every flight's image error in the twin, whatever flies it.
"""

from __future__ import annotations

import numpy as np

from nser.core.errors import DataError
from nser.geometry.camera import pixel_scale
from nser.geometry.obb import keypoints_from_parts
from nser.perception.base import Observation, PerceptionResult

MIN_CAR_PIXELS = 60  # at 640 px width; a smaller blob is "target lost"


class OraclePerception:
    needs_rgb = False

    def __init__(self, width: int, min_car_pixels: float = MIN_CAR_PIXELS) -> None:
        self.min_pixels = max(4, int(round(min_car_pixels * pixel_scale(width) ** 2)))
        self._prev: np.ndarray | None = None

    def reset(self) -> None:
        self._prev = None

    def __call__(self, obs: Observation) -> PerceptionResult:
        if obs.part is None:
            raise DataError(
                "perception=oracle needs the twin's ground-truth part map, which this backend does "
                "not provide; use perception=learned with a real drone or a recording."
            )
        if int((obs.part > 0).sum()) < self.min_pixels:
            return PerceptionResult(None, obs.part)
        kp = keypoints_from_parts(obs.part, prev=self._prev)
        if kp is None:
            return PerceptionResult(None, obs.part)
        self._prev = kp.points
        return PerceptionResult(kp.points, obs.part, str(kp.rule.value), 1.0)
