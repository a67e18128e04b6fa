"""Interaction matrices (image Jacobians) of point features in pixel units, and depth models.

For a point at pixel (u, v) with ū = u − cx, v̄ = v − cy and optical-axis depth Z, the image
motion is ṡ = L·v for the camera velocity screw (OpenCV camera frame: x right, y down, z along
the optical axis). The paper's reduced law keeps only (vx, vy, ωz): the drone flies at fixed
altitude and its gimbal absorbs roll and pitch (paper eq. numerical-stable-efficient-reduced-ibvs).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from nser.geometry.camera import Intrinsics, ground_plane_depth

DEPTH_MODELS = ("constant", "ground_plane")
DEFAULT_Z0 = 1.0  # the authors' depth: Z = 1 m scaled per point, no depth estimate


def _points(points: ArrayLike) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        p = p.reshape(-1, 2)
    return p


def _centred(points: ArrayLike, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    p = _points(points)
    return p[:, 0] - intr.cx, p[:, 1] - intr.cy


def _depths(depths: ArrayLike, n: int) -> np.ndarray:
    z = np.asarray(depths, dtype=float).reshape(-1)
    if z.size == 1:
        return np.full(n, float(z[0]))
    if z.size != n:
        raise ValueError(f"depths must be a scalar or one per point ({n}), got {z.size}")
    return z


def reduced_interaction(points: ArrayLike, intr: Intrinsics, depths: ArrayLike) -> np.ndarray:
    """Stacked (2N, 3) matrix for (vx, vy, ωz): rows [−f/Z, 0, v̄] and [0, −f/Z, −ū]."""
    ub, vb = _centred(points, intr)
    z = _depths(depths, len(ub))
    fz = intr.f / z
    L = np.zeros((2 * len(ub), 3))  # noqa: N806 - the paper's name
    L[0::2, 0] = -fz
    L[0::2, 2] = vb
    L[1::2, 1] = -fz
    L[1::2, 2] = -ub
    return L


def full_interaction(points: ArrayLike, intr: Intrinsics, depths: ArrayLike) -> np.ndarray:
    """Stacked (2N, 6) classical matrix for (vx, vy, vz, ωx, ωy, ωz) (paper eq. ibvs-full)."""
    ub, vb = _centred(points, intr)
    z = _depths(depths, len(ub))
    f = intr.f
    L = np.zeros((2 * len(ub), 6))  # noqa: N806 - the paper's name
    L[0::2, 0] = -f / z
    L[0::2, 2] = ub / z
    L[0::2, 3] = ub * vb / f
    L[0::2, 4] = -(f * f + ub * ub) / f
    L[0::2, 5] = vb
    L[1::2, 1] = -f / z
    L[1::2, 2] = vb / z
    L[1::2, 3] = (f * f + vb * vb) / f
    L[1::2, 4] = -ub * vb / f
    L[1::2, 5] = -ub
    return L


def constant_depth(points: ArrayLike, intr: Intrinsics, z0: float = DEFAULT_Z0) -> np.ndarray:
    """The authors' depth: Z = z0·sqrt(1 + x_n² + y_n²) with x_n = ū/f, y_n = v̄/f."""
    ub, vb = _centred(points, intr)
    with np.errstate(over="ignore", invalid="ignore"):
        return z0 * np.hypot(1.0, np.hypot(ub / intr.f, vb / intr.f))


def _usable(z: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.isfinite(z) & (z > 0.0)


def point_depths(
    points: ArrayLike,
    intr: Intrinsics,
    model: str = "constant",
    *,
    z0: float = DEFAULT_Z0,
    height: float | None = None,
    pitch_down: float | None = None,
) -> np.ndarray:
    """Depth (N,) of each point by the named model, always finite and positive.

    ``"ground_plane"`` (needs camera ``height`` m and gimbal ``pitch_down`` rad) is the true depth
    of ground points; points at or above the horizon have none and fall back to the constant
    model, and anything still unusable (non-finite points) to ``z0``, so no inf goes downstream.
    """
    if model not in DEPTH_MODELS:
        raise ValueError(f"depth model {model!r} is not one of {DEPTH_MODELS}")
    if not (np.isfinite(z0) and z0 > 0.0):
        raise ValueError(f"z0 must be a finite positive depth in metres, got {z0!r}")
    z = constant_depth(points, intr, z0)
    if model == "ground_plane":
        if height is None or pitch_down is None:
            raise ValueError(
                f"depth model 'ground_plane' needs height and pitch_down, got "
                f"height={height!r}, pitch_down={pitch_down!r}"
            )
        zg = ground_plane_depth(_points(points), intr, height, pitch_down)
        z = np.where(_usable(zg), zg, z)
    return np.where(_usable(z), z, z0)
