"""The car's heading on the ground, read from its ordered keypoints and the camera's pose
(pure numpy), and the keypoint order that keeps a heading.

The oriented box alone is symmetric: its front edge is one of four, and the mask splitter picks
it on every frame. On a car the splitter never trained on, that pick can differ between the goal
view and a start view (docs/perception.md), and IBVS then flies to the goal image turned by 90°
or 180°. A parked car does not turn, so once the goal capture has named its front, the front
has a fixed heading on the ground. Each frame's box corners, cast onto the ground with the
drone's yaw and the gimbal's tilt, give four candidate headings 90° apart; the one nearest the
goal's heading names the front (``controller.keypoint_order=heading``). A compass error below
45° cannot change the choice.

Conventions as :mod:`nser.geometry.camera`: world z up, yaw counter-clockwise from +x, OpenCV
camera frame; keypoints [front_1, front_2, back_2, back_1], clockwise on screen.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from nser.geometry.camera import Intrinsics, camera_rotation

# how keypoints are ordered (controller.keypoint_order, perceval.keypoint_order): each frame's
# front/back decision (the paper), or the front held at a heading on the ground
KEYPOINT_ORDERS = ("perception", "heading")

# rays this close to the horizon (the z component of a unit ray) give no usable ground point
MIN_DOWN = 1e-3


def wrap_angle(a: float) -> float:
    """``a`` (rad) brought into [-π, π)."""
    return (float(a) + math.pi) % (2.0 * math.pi) - math.pi


def ground_offsets(uv: ArrayLike, intr: Intrinsics, yaw: float, pitch_down: float) -> np.ndarray:
    """Where the rays of pixels ``uv`` (N, 2) of an ideal pinhole meet the ground (z = 0), as
    world (x, y) offsets from the point below the camera, per metre of camera height; NaN for a
    ray at or above the horizon. Directions between such points do not depend on the height."""
    p = np.asarray(uv, dtype=float).reshape(-1, 2)
    rays = np.stack([(p[:, 0] - intr.cx) / intr.f, (p[:, 1] - intr.cy) / intr.f, np.ones(len(p))])
    d = camera_rotation(float(yaw), float(pitch_down)) @ rays  # (3, N), world axes
    down = -d[2] / np.linalg.norm(d, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (d[:2] / -d[2]).T
    out[~(down > MIN_DOWN)] = np.nan
    return out


def front_heading(
    keypoints: ArrayLike, intr: Intrinsics, yaw: float, pitch_down: float
) -> float | None:
    """Heading (rad) on the ground of back → front of ordered keypoints (4, 2): from the middle
    of the back edge to the middle of the front edge, both cast onto the ground; ``None`` when a
    corner lies above the horizon or the two middles coincide."""
    g = ground_offsets(keypoints, intr, yaw, pitch_down)
    if g.shape != (4, 2) or not np.isfinite(g).all():
        return None
    d = (g[0] + g[1] - g[2] - g[3]) / 2.0
    if float(np.hypot(*d)) < 1e-9:
        return None
    return math.atan2(float(d[1]), float(d[0]))


def heading_shift(
    keypoints: ArrayLike, intr: Intrinsics, yaw: float, pitch_down: float, heading: float
) -> int | None:
    """The cyclic shift ``k`` for which ``np.roll(keypoints, -k, axis=0)`` has its front
    heading nearest ``heading`` (rad); ``None`` when the box cannot be cast onto the ground."""
    kp = np.asarray(keypoints, dtype=float).reshape(4, 2)
    gaps = []
    for k in range(4):
        h = front_heading(np.roll(kp, -k, axis=0), intr, yaw, pitch_down)
        if h is None:
            return None
        gaps.append(abs(wrap_angle(h - heading)))
    return int(np.argmin(gaps))


def image_heading(
    uv: ArrayLike, intr: Intrinsics, yaw: float, pitch_down: float, heading: float
) -> np.ndarray | None:
    """The unit image direction (du, dv) in which the ground heading ``heading`` (rad) runs at
    pixel ``uv`` of an ideal pinhole: where the car's nose points on screen, at the car. The
    pixel's ray is cast onto the ground, stepped along the heading and projected back; ``None``
    when the ray misses the ground or the step projects onto the same pixel."""
    g = ground_offsets(uv, intr, yaw, pitch_down)[0]
    if not np.isfinite(g).all():
        return None
    rot = camera_rotation(float(yaw), float(pitch_down))
    step = 0.01 * max(1.0, float(np.hypot(*g)))  # metres per metre of camera height
    ends = np.array([[g[0], g[1], -1.0], [g[0], g[1], -1.0]])
    ends[1, :2] += step * np.array([math.cos(heading), math.sin(heading)])
    px = intr.project(ends @ rot)  # world offsets → camera frame (rot is world-from-camera)
    d = px[1] - px[0]
    n = float(np.hypot(*d))
    if not np.isfinite(n) or n < 1e-9:
        return None
    return d / n


def heading_input(yaw: np.ndarray | float, car_heading: np.ndarray | float) -> np.ndarray:
    """The heading a student is told: (cos, sin) of the drone's yaw relative to the car's nose,
    float32 (..., 2). At the goal, behind the car, the angle is 0; in front of it, facing the
    nose, ±π: the two views a car's unseen shape can make alike. A mirrored frame mirrors the
    angle (sin changes sign: :data:`HEADING_MIRROR`)."""
    a = np.asarray(yaw, np.float64) - np.asarray(car_heading, np.float64)
    return np.stack([np.cos(a), np.sin(a)], axis=-1).astype(np.float32)


HEADING_MIRROR = np.array([1.0, -1.0], np.float32)
