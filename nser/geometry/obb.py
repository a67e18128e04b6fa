"""Oriented box of the car mask and the front-first clockwise order of its 4 corners.

The IBVS features are the corners of the minimum-area rectangle of the car mask's largest
contour (docs/design.md). A rectangle alone is symmetric, so its corners would swap from frame to
frame; the front/back part map (mask splitter or twin ground truth) breaks the symmetry: the two
corners furthest along the back→front axis form the front edge. Image coordinates are OpenCV's
(x right, y down); "clockwise" always means clockwise *on screen*, which in these coordinates is
a positive shoelace sum Σ x_i·y_{i+1} − x_{i+1}·y_i.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import cv2
import numpy as np
from numpy.typing import ArrayLike

PART_BACKGROUND = 0
PART_FRONT = 1
PART_BACK = 2

# A part smaller than this (pixels) is treated as missing: a few stray splitter pixels must not
# decide the car's orientation. The car covers ≈ 3000 px at 640×360, ≈ 750 px at 320×180.
MIN_PART_PIXELS = 20

# Reference centroids closer than this (pixels) give no usable back→front direction.
MIN_AXIS_PX = 1.0


class OrderRule(str, Enum):
    """Which rule decided the front edge (logged so that fallbacks can be counted)."""

    PARTS = "parts"  # front and back centroids both present
    ONE_PART = "one_part"  # one part missing: the whole-mask centroid stands in for it
    PREVIOUS = "previous"  # no usable part: the cyclic order closest to the previous keypoints
    TOP_EDGE = "top_edge"  # nothing else: the top edge (smallest mean y) is called the front


@dataclass(frozen=True)
class Keypoints:
    """Ordered keypoints [front_1, front_2, back_2, back_1] (4, 2) and the rule that ordered them."""

    points: np.ndarray
    rule: OrderRule


def _binary(mask: ArrayLike) -> np.ndarray:
    return (np.asarray(mask) > 0).astype(np.uint8)


def largest_contour(mask: ArrayLike) -> np.ndarray | None:
    """Outer contour (K, 1, 2) of the largest blob; ``None`` for an empty mask.

    The largest, not the first, contour: the authors' first-contour choice picks up specks.
    Ties in area (e.g. 1-pixel or line blobs of zero area) go to the contour with more vertices.
    """
    contours, _ = cv2.findContours(_binary(mask), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    return max(contours, key=lambda c: (cv2.contourArea(c), len(c)))


def _box_corners(contour: np.ndarray) -> np.ndarray:
    return cv2.boxPoints(cv2.minAreaRect(contour)).astype(np.float64)


def oriented_box(mask: ArrayLike) -> np.ndarray | None:
    """Corners (4, 2) of the minimum-area rectangle of the largest contour; ``None`` if empty."""
    contour = largest_contour(mask)
    return None if contour is None else _box_corners(contour)


def mask_centroid(mask: ArrayLike) -> np.ndarray | None:
    """Centroid (x, y) from image moments of the binary mask; ``None`` if empty.

    Moments weigh every pixel; the mean of contour vertices (the authors' choice) depends on how
    many vertices each side of the contour happens to have.
    """
    m = cv2.moments(_binary(mask), binaryImage=True)
    if m["m00"] <= 0:
        return None
    return np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])


def shoelace(points: ArrayLike) -> float:
    """Σ x_i·y_{i+1} − x_{i+1}·y_i (twice the signed area); > 0 ⇔ clockwise on screen."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    q = np.roll(p, -1, axis=0)
    return float(np.sum(p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]))


def clockwise(corners: ArrayLike) -> np.ndarray:
    """Corners sorted clockwise on screen around their mean (y down: increasing atan2 angle)."""
    p = np.asarray(corners, dtype=float).reshape(-1, 2)
    c = p.mean(axis=0)
    angle = np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0])
    return p[np.argsort(angle, kind="stable")]


def _axis(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
    """Direction a − b, or ``None`` when a reference is missing or the two nearly coincide."""
    if a is None or b is None:
        return None
    d = np.asarray(a, dtype=float).reshape(2) - np.asarray(b, dtype=float).reshape(2)
    if not np.all(np.isfinite(d)) or float(np.hypot(*d)) < MIN_AXIS_PX:
        return None
    return d


def _front_edge_start(cw: np.ndarray, axis: np.ndarray) -> int:
    """Index i such that (cw[i], cw[i+1]) is the edge furthest along ``axis``.

    Maximising the projection sum over *edges* (not the two largest single projections) keeps the
    front pair adjacent even when the axis is nearly diagonal and projections tie.
    """
    proj = cw @ axis
    return int(np.argmax(proj + np.roll(proj, -1)))


def closest_shift(cw: np.ndarray, prev: np.ndarray) -> int:
    """The cyclic shift k of corners ``cw`` (4, 2) that brings ``np.roll(cw, -k)`` closest to
    ``prev`` (4, 2), by the sum of point distances."""
    costs = [np.linalg.norm(np.roll(cw, -k, axis=0) - prev, axis=1).sum() for k in range(4)]
    return int(np.argmin(costs))


def _top_edge_start(cw: np.ndarray) -> int:
    y = cw[:, 1]
    return int(np.argmin(y + np.roll(y, -1)))


def keypoints_from_corners(
    corners: ArrayLike,
    front_c: ArrayLike | None,
    back_c: ArrayLike | None,
    prev: ArrayLike | None = None,
    *,
    mask_c: ArrayLike | None = None,
) -> Keypoints:
    """Order box corners front-first clockwise on screen, recording which rule decided.

    Rules, first applicable wins: both part centroids (axis back→front); one part with the
    whole-mask centroid ``mask_c`` for the missing one; the cyclic shift closest to ``prev``
    (sum of point distances); the top edge.
    """
    cw = clockwise(corners)
    if cw.shape != (4, 2):
        raise ValueError(f"corners must be 4 points (4, 2), got shape {np.shape(corners)}")
    fc = None if front_c is None else np.asarray(front_c, dtype=float)
    bc = None if back_c is None else np.asarray(back_c, dtype=float)
    mc = None if mask_c is None else np.asarray(mask_c, dtype=float)

    axis = _axis(fc, bc)
    if axis is not None:
        return Keypoints(np.roll(cw, -_front_edge_start(cw, axis), axis=0), OrderRule.PARTS)
    if (fc is None) != (bc is None):
        axis = _axis(fc, mc) if fc is not None else _axis(mc, bc)
        if axis is not None:
            start = _front_edge_start(cw, axis)
            return Keypoints(np.roll(cw, -start, axis=0), OrderRule.ONE_PART)
    if prev is not None:
        p = np.asarray(prev, dtype=float)
        if p.shape == (4, 2) and np.all(np.isfinite(p)):
            return Keypoints(np.roll(cw, -closest_shift(cw, p), axis=0), OrderRule.PREVIOUS)
    return Keypoints(np.roll(cw, -_top_edge_start(cw), axis=0), OrderRule.TOP_EDGE)


def order_keypoints(
    corners: ArrayLike,
    front_c: ArrayLike | None,
    back_c: ArrayLike | None,
    prev: ArrayLike | None = None,
    *,
    mask_c: ArrayLike | None = None,
) -> np.ndarray:
    """[front_1, front_2, back_2, back_1] (4, 2); see :func:`keypoints_from_corners`."""
    return keypoints_from_corners(corners, front_c, back_c, prev, mask_c=mask_c).points


def keypoints_from_parts(
    part_map: ArrayLike,
    prev: ArrayLike | None = None,
    *,
    min_part_pixels: int = MIN_PART_PIXELS,
) -> Keypoints | None:
    """Ordered box keypoints of a part map (0 background, 1 front, 2 back); ``None`` if empty.

    Only the largest blob counts, for the box and for the part centroids alike, so that a stray
    blob of one part cannot pull its centroid across the car.
    """
    parts = np.asarray(part_map)
    mask = (parts > 0).astype(np.uint8)
    contour = largest_contour(mask)
    if contour is None:
        return None
    blob = np.zeros_like(mask)
    cv2.drawContours(blob, [contour], -1, 1, thickness=cv2.FILLED)
    blob &= mask

    def part_centroid(label: int) -> np.ndarray | None:
        part = (parts == label) & (blob > 0)
        if int(np.count_nonzero(part)) < min_part_pixels:
            return None
        return mask_centroid(part)

    return keypoints_from_corners(
        _box_corners(contour),
        part_centroid(PART_FRONT),
        part_centroid(PART_BACK),
        prev,
        mask_c=mask_centroid(blob),
    )
