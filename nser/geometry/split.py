"""The paper's annotation rule: split a car mask by a clicked front point (pure numpy/OpenCV).

The centroid c comes from image moments; pixels p with (p − c)·(front − c) > 0 are front, the
rest back — a straight split across the car, perpendicular to the clicked direction.
"""

from __future__ import annotations

import numpy as np

from nser.geometry.obb import PART_BACK, PART_FRONT, mask_centroid


def split_by_front_point(mask: np.ndarray, front_xy: tuple[float, float]) -> np.ndarray:
    """Part map (uint8 0/1/2) of ``mask`` split at its centroid toward ``front_xy`` (pixels)."""
    m = np.asarray(mask) > 0
    part = np.zeros(m.shape, np.uint8)
    c = mask_centroid(m)
    if c is None:
        return part
    d = np.asarray(front_xy, float) - c
    v, u = np.nonzero(m)
    dots = (u - c[0]) * d[0] + (v - c[1]) * d[1]  # index coordinates, like the moments
    part[v, u] = np.where(dots > 0, PART_FRONT, PART_BACK)
    return part
