"""Goal features: the keypoints seen from the goal pose, captured once and stored as JSON."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nser.core.errors import DataError, NserError
from nser.core.io import read_json, write_json
from nser.geometry.camera import Intrinsics


def capture_goal(backend, perception, gimbal_deg: float) -> np.ndarray:
    """Put the twin drone at the goal pose and run the same perception on what it sees."""
    backend.start("goal", seed=0, gimbal_deg=gimbal_deg)
    perception.reset()
    res = perception(backend.observe(rgb=perception.needs_rgb))
    perception.reset()
    if res.keypoints is None:
        raise NserError(
            "the car is not visible from the goal pose, so no goal features could be captured; check sim.goal and the perception checkpoints."
        )
    return np.asarray(res.keypoints, float)


def save_goal(path: Path, points: np.ndarray, intr: Intrinsics, **info) -> Path:
    return write_json(
        path,
        {"points": np.asarray(points).tolist(), "width": intr.width, "height": intr.height, **info},
    )


def load_goal(path: str | Path, intr: Intrinsics) -> np.ndarray:
    """Goal keypoints (4, 2) from JSON, rescaled if stored at another resolution."""
    doc = read_json(path)
    pts = np.asarray(doc.get("points") if isinstance(doc, dict) else doc, dtype=float)
    if pts.shape != (4, 2) or not np.all(np.isfinite(pts)):
        raise DataError(
            f"goal file {path}: 'points' must be 4 finite [u, v] pairs (shape (4, 2)), got shape {pts.shape}. Re-capture it with python -m nser.fly goal.capture_only=true."
        )
    if isinstance(doc, dict) and "width" in doc and int(doc["width"]) != intr.width:
        pts = pts * (intr.width / float(doc["width"]))
    return pts
