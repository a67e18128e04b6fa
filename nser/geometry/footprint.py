"""How much ground a mask covers (pure numpy): the car's size prior.

A flat car-like patch of the floor (a dark mat, a printed car) can outscore the car in a YOLO
search, most of all on a car and floor training never saw. The patches differ from the car in
size on the ground: cast onto the floor with the camera's height and tilt, a 0.3 m car covers
about 0.05 m², a 0.5 m mat about 0.25 m². The drone knows its height and gimbal, and the user
knows the car, so a search can prefer the instance of the car's size
(``perception.footprint``, :func:`nser.perception.yolo.pick_instance`).

The area is that of the mask's pixels on the ground plane z = 0: a car's visible sides cast
beyond its true footprint, so it is a "seen" area, larger than length × width and changing
with the view by about ±20 %. The camera's yaw does not change it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nser.geometry.camera import Intrinsics
from nser.geometry.heading import ground_offsets

# the log of the area ratio to the reference at which an instance's log-score falls by 1/2. A
# car's seen area grows up to 1.5× from the goal view to others (the held-out car: 0.043 m² at
# the goal, 0.043–0.066 m² over the second renderer's frames), which then costs 0.09; a patch
# 2.5× the car's costs 0.87, as much as a confidence 0.42× the car's. ln 1.5 took three
# frames' mats there over the car (docs/results.md)
FOOTPRINT_SIGMA = math.log(2.0)


@dataclass(frozen=True)
class GroundView:
    """What casts a frame's pixels onto the ground: the camera's intrinsics at the frame's
    resolution, its tilt below the horizon (rad) and its height above the ground (m)."""

    intr: Intrinsics
    pitch_down: float
    height: float


def ground_area(mask: np.ndarray, intr: Intrinsics, pitch_down: float, height: float) -> float:
    """Area (m²) on the ground of the ``mask``'s pixels (H, W bool) seen by a camera ``height``
    m above it, tilted ``pitch_down`` rad, with ``intr`` at the mask's resolution; ``inf``
    when a pixel's ray does not meet the ground (at or above the horizon)."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return 0.0
    uv = np.stack([xs, ys], 1).astype(float)
    g = [
        ground_offsets(intr.undistort(uv + d), intr, 0.0, pitch_down)
        for d in ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0))
    ]
    if not all(np.isfinite(x).all() for x in g):
        return math.inf
    a, b = g[1] - g[0], g[2] - g[0]
    return float(np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum() * height**2)


def size_penalty(areas: np.ndarray, reference: float, sigma: float = FOOTPRINT_SIGMA) -> np.ndarray:
    """Log-score penalties of instances of ground ``areas`` against the car's ``reference``
    (m²): (ln(area / reference))² / (2 σ²), ``inf`` for an area that is 0 or not finite."""
    a = np.asarray(areas, float).reshape(-1)
    out = np.full(a.shape, np.inf)
    ok = np.isfinite(a) & (a > 0)
    out[ok] = np.log(a[ok] / float(reference)) ** 2 / (2.0 * float(sigma) ** 2)
    return out
