"""The paper's flight metrics (Table 3) and their aggregation (``metrics.json``, DESIGN §6).

Over the last 3 s before landing: mean error norm (px), IoU of the goal vs current points (the
quadrilaterals, and the authors' axis-aligned boxes of the points); flight time (s) and distance
(m) from tracking start to landing; success = landed on a goal condition.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping

import numpy as np
import pandas as pd

from nser.flight.termination import SUCCESS
from nser.geometry.iou import bbox_iou, quad_iou

LAST_S = 3.0
METRIC_KEYS = ("error_px", "iou", "iou_bbox", "time_s", "distance_m")


def keypoints(df: pd.DataFrame, prefix: str) -> np.ndarray:
    """(N, 4, 2) keypoints stored as columns ``{prefix}u0, {prefix}v0, ...``."""
    cols = [f"{prefix}{ax}{i}" for i in range(4) for ax in "uv"]
    return df[cols].to_numpy(float).reshape(-1, 4, 2)


def flight_metrics(df: pd.DataFrame, status: str, last_s: float = LAST_S) -> dict:
    """Metrics of one flight log (rows of :func:`nser.flight.loop.fly`)."""
    if df.empty:
        return {"status": status, "success": False, **{k: math.nan for k in METRIC_KEYS}}
    t = df["t"].to_numpy(float)
    tail = df[t >= t[-1] - last_s]
    kp, goal = keypoints(tail, "kp_"), keypoints(tail, "goal_")
    ok = np.isfinite(kp).all(axis=(1, 2))
    err = tail["error_px"].to_numpy(float)[ok]
    ious = [quad_iou(a, b) for a, b in zip(kp[ok], goal[ok], strict=True)]
    bious = [bbox_iou(a, b) for a, b in zip(kp[ok], goal[ok], strict=True)]
    dist = df["distance"].to_numpy(float)
    return {
        "status": status,
        "success": status in SUCCESS,
        "error_px": float(err.mean()) if err.size else math.nan,
        "iou": float(np.mean(ious)) if ious else math.nan,
        "iou_bbox": float(np.mean(bious)) if bious else math.nan,
        "time_s": float(t[-1] - t[0]),
        "distance_m": float(dist[-1] - dist[0]) if np.isfinite(dist).all() else math.nan,
    }


def _mean(values: Iterable[float]) -> float | None:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    return float(v.mean()) if v.size else None


def _std(values: Iterable[float]) -> float | None:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    return float(v.std()) if v.size else None


def aggregate(flights: list[Mapping]) -> dict:
    """M of DESIGN §6 over flights: runs, success_rate, metric means (and stds), status_counts."""
    out: dict = {
        "runs": len(flights),
        "success_rate": float(np.mean([f["success"] for f in flights])) if flights else 0.0,
    }
    for k in METRIC_KEYS:
        out[k] = _mean(f[k] for f in flights)
        out[f"{k}_std"] = _std(f[k] for f in flights)
    out["status_counts"] = dict(Counter(f["status"] for f in flights))
    return out


def metrics_document(
    flights: list[Mapping], controller: str, perception: str, poses: list[str], **extra
) -> dict:
    """The ``metrics.json`` document: per pose and overall."""
    per_pose = {p: aggregate([f for f in flights if f["pose"] == p]) for p in poses}
    return {
        "controller": controller,
        "perception": perception,
        "runs": len(flights),
        "poses": per_pose,
        "mean": aggregate(flights),
        **extra,
    }
