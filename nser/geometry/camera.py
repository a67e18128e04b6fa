"""Pinhole camera model of the Anafi stream and the gimbal-stabilised camera pose (pure numpy).

Conventions (docs/design.md): world z up, car at the origin facing +x; the camera frame is OpenCV's
(x right, y down, z forward). Every pixel threshold of the paper is stated at 640 px width and is
scaled with :func:`pixel_scale`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from nser.geometry.calibration import Calibration

REF_WIDTH = 640
REF_HEIGHT = 360
REF_HFOV_DEG = 69.0  # Anafi stream: f = 465.603 px at 640 px width


def pixel_scale(width: int) -> float:
    """Factor that converts a pixel threshold stated at 640 px width to ``width``."""
    return float(width) / REF_WIDTH


@dataclass(frozen=True)
class Intrinsics:
    """Square-pixel pinhole intrinsics; ``f`` in pixels, principal point at (cx, cy).

    ``lens``: the real camera's calibration when its frames are not this ideal pinhole (lens
    distortion or non-square pixels, :mod:`nser.geometry.calibration`); pixels measured in such
    a frame go through :meth:`undistort` before any pinhole geometry (IBVS) is applied to them.
    """

    width: int
    height: int
    f: float
    cx: float
    cy: float
    lens: Calibration | None = field(default=None, compare=False, repr=False)

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_deg: float = REF_HFOV_DEG) -> Intrinsics:
        f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(int(width), int(height), f, width / 2.0, height / 2.0)

    @classmethod
    def from_calibration(cls, cal: Calibration) -> Intrinsics:
        """The ideal pinhole of a calibrated camera (f = fx), carrying the lens when it matters."""
        ideal = cal.intrinsics()
        return cls(
            ideal.width, ideal.height, ideal.f, ideal.cx, ideal.cy, None if cal.is_ideal else cal
        )

    @property
    def centred(self) -> bool:
        """Principal point at the image centre (what pybullet's ``fov`` projection assumes)."""
        return math.isclose(self.cx, self.width / 2.0) and math.isclose(self.cy, self.height / 2.0)

    def undistort(self, uv: np.ndarray | None) -> np.ndarray | None:
        """Pixels of a real frame → pixels of this ideal pinhole (unchanged without a lens)."""
        if uv is None or self.lens is None:
            return uv
        return self.lens.undistort(uv).reshape(np.shape(uv))

    def distort(self, uv: np.ndarray | None) -> np.ndarray | None:
        """Pixels of this ideal pinhole → pixels of the real frame (unchanged without a lens)."""
        if uv is None or self.lens is None:
            return uv
        return self.lens.distort(uv).reshape(np.shape(uv))

    @property
    def hfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.width / (2.0 * self.f)))

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view: what pybullet's ``fov`` argument means."""
        return math.degrees(2.0 * math.atan(self.height / (2.0 * self.f)))

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the usual name
        return np.array([[self.f, 0.0, self.cx], [0.0, self.f, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, factor: float) -> Intrinsics:
        """Intrinsics of the same camera at ``factor`` times the resolution (supersampling)."""
        w, h = int(round(self.width * factor)), int(round(self.height * factor))
        lens = None if self.lens is None else self.lens.scaled(w, h)
        return Intrinsics(w, h, self.f * factor, self.cx * factor, self.cy * factor, lens)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project camera-frame points (N, 3) to pixels (N, 2); points behind give NaN."""
        p = np.asarray(points_cam, dtype=float).reshape(-1, 3)
        z = np.where(p[:, 2] > 1e-9, p[:, 2], np.nan)
        return np.stack([self.f * p[:, 0] / z + self.cx, self.f * p[:, 1] / z + self.cy], axis=1)

    def unproject(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3) of pixels (N, 2) at optical-axis depth ``depth`` (N,)."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        z = np.asarray(depth, dtype=float).reshape(-1)
        return np.stack(
            [(uv[:, 0] - self.cx) * z / self.f, (uv[:, 1] - self.cy) * z / self.f, z], 1
        )

    @classmethod
    def from_dict(cls, d: dict) -> Intrinsics:
        """Inverse of :meth:`to_dict` (a run's ``meta.json`` intrinsics), the lens included."""
        lens = None
        if d.get("lens"):
            from nser.geometry.calibration import from_matrix

            ld = d["lens"]
            lens = from_matrix(
                ld["K"], ld["width"], ld["height"], ld.get("dist"), ld.get("source", "")
            )
        return cls(
            int(d["width"]), int(d["height"]), float(d["f"]), float(d["cx"]), float(d["cy"]), lens
        )

    def to_dict(self) -> dict:
        d = {"width": self.width, "height": self.height, "f": self.f, "cx": self.cx, "cy": self.cy}
        if self.lens is not None:
            d["lens"] = self.lens.to_dict()
        return d


def camera_rotation(yaw: float, pitch_down: float) -> np.ndarray:
    """World-from-camera rotation (columns: camera x/right, y/down, z/forward in world axes).

    ``yaw`` is the heading (rad, counter-clockwise from +x), ``pitch_down`` the gimbal tilt below
    the horizon (rad, 0 = horizontal, pi/2 = straight down). The gimbal keeps roll at zero.
    """
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch_down), math.sin(pitch_down)
    forward = np.array([cp * cy, cp * sy, -sp])
    right = np.array([sy, -cy, 0.0])
    down = np.cross(forward, right)
    return np.stack([right, down, forward], axis=1)


def world_to_camera(points_world: np.ndarray, cam_pos: np.ndarray, R_wc: np.ndarray) -> np.ndarray:  # noqa: N803
    """Transform world points (N, 3) into the camera frame given its position and rotation."""
    return (np.asarray(points_world, float).reshape(-1, 3) - np.asarray(cam_pos, float)) @ R_wc


def ground_plane_depth(
    uv: np.ndarray, intr: Intrinsics, height: float, pitch_down: float
) -> np.ndarray:
    """Optical-axis depth Z of ground points (z = 0) seen at pixels ``uv`` (N, 2).

    With the camera ``height`` m above the ground and tilted ``pitch_down`` rad, the ray of
    normalised coordinates (x, y, 1) meets the ground at Z = h / (sin θ + y cos θ). Rays at or
    above the horizon get ``inf`` (no ground intersection).
    """
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    y = (uv[:, 1] - intr.cy) / intr.f
    denom = math.sin(pitch_down) + y * math.cos(pitch_down)
    with np.errstate(divide="ignore"):
        return np.where(denom > 1e-9, height / np.maximum(denom, 1e-12), np.inf)
