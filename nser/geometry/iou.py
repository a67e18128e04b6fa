"""Overlap of goal and current keypoints (paper Table 3 metric).

The authors report the IoU of the keypoints' axis-aligned boxes (:func:`bbox_iou`); the IoU of
the quadrilaterals themselves (:func:`quad_iou`) also sees the yaw error, so both are reported.
Both return a float in [0, 1] and never NaN.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from shapely.geometry import MultiPoint, Polygon


def _finite_points(points: ArrayLike) -> np.ndarray | None:
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    return p if len(p) and np.all(np.isfinite(p)) else None


def _polygon(points: np.ndarray):
    """Polygon of the points in their order; its convex hull when that order self-intersects.

    Four box corners in a wrong order form a bow-tie; the hull is the box they meant.
    """
    if len(points) >= 3:
        poly = Polygon(points)
        if poly.is_valid:
            return poly
    return MultiPoint([tuple(p) for p in points]).convex_hull


def quad_iou(a: ArrayLike, b: ArrayLike) -> float:
    """Intersection over union of two quadrilaterals (4, 2); 0.0 when degenerate."""
    pa, pb = _finite_points(a), _finite_points(b)
    if pa is None or pb is None:
        return 0.0
    ga, gb = _polygon(pa), _polygon(pb)
    union = ga.union(gb).area
    if not np.isfinite(union) or union <= 0.0:
        return 0.0
    iou = ga.intersection(gb).area / union
    return float(np.clip(iou, 0.0, 1.0)) if np.isfinite(iou) else 0.0


def bbox_iou(a: ArrayLike, b: ArrayLike) -> float:
    """IoU of the axis-aligned boxes of two point sets (the authors' metric); 0.0 if degenerate."""
    pa, pb = _finite_points(a), _finite_points(b)
    if pa is None or pb is None:
        return 0.0
    (ax0, ay0), (ax1, ay1) = pa.min(axis=0), pa.max(axis=0)
    (bx0, by0), (bx1, by1) = pb.min(axis=0), pb.max(axis=0)
    iw = max(0.0, min(ax1, bx1) - max(ax0, bx0))
    ih = max(0.0, min(ay1, by1) - max(ay0, by0))
    inter = iw * ih
    union = (ax1 - ax0) * (ay1 - ay0) + (bx1 - bx0) * (by1 - by0) - inter
    if not np.isfinite(union) or union <= 0.0:
        return 0.0
    iou = inter / union
    return float(np.clip(iou, 0.0, 1.0)) if np.isfinite(iou) else 0.0
