"""Goal features: the keypoints seen from the goal pose, captured once and stored as JSON."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nser.core.errors import DataError, NserError
from nser.core.io import read_json, write_json
from nser.geometry.camera import Intrinsics
from nser.geometry.footprint import ground_area


@dataclass(frozen=True)
class GoalView:
    """Goal keypoints (4, 2) and the drone's yaw (rad, the backend's frame) when they were seen;
    the yaw is NaN where the backend reports none. ``area_m2``: the ground the car's mask covers
    there (the reference of ``perception.footprint.area_m2``), where the perception gives parts."""

    points: np.ndarray
    yaw: float
    area_m2: float | None = None


def capture_goal_view(backend, perception, gimbal_deg: float) -> GoalView:
    """Put the twin drone at the goal pose and run the same perception on what it sees."""
    backend.start("goal", seed=0, gimbal_deg=gimbal_deg)
    if hasattr(perception, "set_gimbal"):
        perception.set_gimbal(gimbal_deg)
    perception.reset()
    obs = backend.observe(rgb=perception.needs_rgb)
    res = perception(obs)
    perception.reset()
    if res.keypoints is None:
        raise NserError(
            "the car is not visible from the goal pose, so no goal features could be captured; check sim.goal and the perception checkpoints."
        )
    z = (obs.pose or {}).get("z")
    area = None
    if res.part is not None and z is not None:  # the reference of perception.footprint
        area = ground_area(res.part > 0, backend.intr, math.radians(gimbal_deg), float(z))
    yaw = float((obs.pose or {}).get("yaw", math.nan))
    return GoalView(np.asarray(res.keypoints, float), yaw, area)


def capture_goal(backend, perception, gimbal_deg: float) -> np.ndarray:
    """The goal keypoints of :func:`capture_goal_view`."""
    return capture_goal_view(backend, perception, gimbal_deg).points


def save_goal(
    path: Path, points: np.ndarray, intr: Intrinsics, heading: float | None = None, **info
) -> Path:
    """Goal keypoints as JSON, with the car's heading (rad) where the capture gave one."""
    doc = {"points": np.asarray(points).tolist(), "width": intr.width, "height": intr.height}
    if heading is not None:
        doc["heading"] = float(heading)
    return write_json(path, {**doc, **info})


def load_goal_heading(path: str | Path) -> float | None:
    """The car's heading (rad) a goal file records (``heading``, written with a twin capture),
    or ``None``; a value that is not a finite number is refused."""
    doc = read_json(path)
    h = doc.get("heading") if isinstance(doc, dict) else None
    if h is None:
        return None
    if isinstance(h, bool) or not isinstance(h, int | float) or not math.isfinite(h):
        raise DataError(
            f"goal file {path}: 'heading' must be a finite angle in radians, got {h!r}. "
            "Re-capture it with python -m nser.fly fly.capture_only=true."
        )
    return float(h)


def load_goal(path: str | Path, intr: Intrinsics) -> np.ndarray:
    """Goal keypoints (4, 2) from JSON, rescaled if stored at another resolution of the same
    aspect; refused (DataError naming the file) when not 4 finite, distinct points in the image."""
    doc = read_json(path)
    redo = "Re-capture it with python -m nser.fly fly.capture_only=true."
    raw = doc.get("points") if isinstance(doc, dict) else doc
    try:
        pts = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        pts = np.full((0,), np.nan)
    if pts.shape != (4, 2) or not np.all(np.isfinite(pts)):
        raise DataError(
            f"goal file {path}: 'points' must be 4 finite [u, v] pairs (shape (4, 2)), got {str(raw)[:80]}. {redo}"
        )
    if isinstance(doc, dict) and ("width" in doc or "height" in doc):
        w, h = (
            doc.get("width"),
            doc.get("height", intr.height * (doc.get("width") or 0) / intr.width),
        )
        if not all(
            isinstance(v, int | float) and not isinstance(v, bool) and v > 0 for v in (w, h)
        ):
            raise DataError(
                f"goal file {path}: width and height must be positive pixel counts, got {w!r} × {h!r}. {redo}"
            )
        if abs(h * intr.width / w - intr.height) > 1.0:
            raise DataError(
                f"goal file {path} was captured at {w:g}×{h:g}, another aspect than the camera's "
                f"{intr.width}×{intr.height}; its points cannot be rescaled. {redo}"
            )
        pts = pts * (intr.width / float(w))
    if not (
        np.all(pts >= -1.0)
        and np.all(pts[:, 0] <= intr.width + 1)
        and np.all(pts[:, 1] <= intr.height + 1)
    ):
        raise DataError(
            f"goal file {path}: points {pts.round(1).tolist()} lie outside the {intr.width}×{intr.height} image. {redo}"
        )
    gaps = np.linalg.norm(pts[:, None] - pts[None], axis=-1)[np.triu_indices(4, 1)]
    if gaps.min() < 0.5:
        raise DataError(
            f"goal file {path}: points {pts.round(1).tolist()} are not 4 distinct keypoints. {redo}"
        )
    return pts
