"""The paper's annotation rule: split a car mask by a clicked front point (pure numpy/OpenCV).

The centroid c comes from image moments; pixels p with (p − c)·(front − c) > 0 are front, the
rest back — a straight split across the car, perpendicular to the clicked direction.
"""

from __future__ import annotations

import numpy as np

from nser.geometry.camera import Intrinsics
from nser.geometry.heading import image_heading
from nser.geometry.obb import PART_BACK, PART_FRONT, mask_centroid

# what a twin's part map means (sim.part_labels): ``annotation`` (the default), the paper's
# annotation rule (:func:`heading_split`), as ``nser.annotate`` labels real frames; ``body``,
# each pixel's surface point in front of or behind the plane across the car's heading through
# its footprint centre
PART_LABELS = ("annotation", "body")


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


def heading_split(
    mask: np.ndarray, intr: Intrinsics, yaw: float, pitch_down: float, heading: float
) -> np.ndarray | None:
    """The annotation rule with the front given by the car's ground ``heading`` (rad), not a
    click: the mask split at its centroid, square to where the nose points on screen there
    (:func:`nser.geometry.heading.image_heading`, the direction a told splitter is given). It is
    the label a user of ``nser.annotate`` gives by clicking straight ahead of the car's middle.
    ``None`` for an empty mask or a centroid whose ray misses the ground."""
    m = np.asarray(mask) > 0
    c = mask_centroid(m)
    if c is None:
        return None
    d = image_heading(
        intr.undistort(np.asarray(c, float).reshape(1, 2)), intr, yaw, pitch_down, heading
    )
    if d is None:
        return None
    return split_by_front_point(m, (c[0] + d[0], c[1] + d[1]))


def part_map_as(
    part: np.ndarray,
    labels: str,
    intr: Intrinsics,
    yaw: float,
    pitch_down: float,
    heading: float,
) -> np.ndarray:
    """A renderer's body part map in the meaning ``labels`` (:data:`PART_LABELS`) names: as it
    comes for ``body``; for ``annotation`` the same car pixels split by :func:`heading_split`
    (kept as they come where that has no split: an empty mask, a centroid off the ground)."""
    if labels == "body" or not np.any(part):
        return part
    split = heading_split(np.asarray(part) > 0, intr, yaw, pitch_down, heading)
    return part if split is None else split
