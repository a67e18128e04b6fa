"""The paper's flight metrics (Table 3) and their aggregation (``metrics.json``).

Over the last 3 s before landing: mean error norm (px), IoU of the goal vs current points (the
quadrilaterals, and the authors' axis-aligned boxes of the points); flight time (s) and distance
(m) from tracking start to landing.

A flight *terminated by rule* when it ended on a goal rule (the teacher's hard or soft rule, the
student's small-command rule); it *converged* when its final error — the median of the last
``window`` measured error norms, the hard rule's own statistic — is within the hard rule's
threshold (40 px at 640 px width, scaled with the width). A *success* is both: a flight that
stopped on a rule far from the goal is not an arrival. The error is the twin's monitor (the
oracle) for any controller; without a monitor (the real drone) it is the teacher's own
perception, and a student flight has no measured error: converged and success are then ``None``
(not judged) and rates count the judged flights only.

Aggregates carry 95 % intervals: Wilson score intervals for the rates, seeded percentile
bootstrap intervals of the mean for the continuous metrics.
"""

from __future__ import annotations

import io
import math
import os
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from nser.geometry.camera import pixel_scale
from nser.geometry.iou import bbox_iou, quad_iou
from nser.ibvs.termination import SUCCESS, TerminationConfig

LAST_S = 3.0
METRIC_KEYS = ("error_px", "iou", "iou_bbox", "time_s", "distance_m")
RATE_KEYS = ("success", "converged", "terminated_by_rule")  # per flight: True / False / None
CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 9999
BOOTSTRAP_SEED = 0  # fixed: the same flights give the same intervals, byte for byte
# Flight-log columns measured on the wall clock (the controller's own time per frame): they
# differ run to run; every other column, and metrics.json, is a function of config and seed.
WALL_CLOCK_COLUMNS = ("ctrl_ms",)


def arrival_px(termination: Mapping[str, Any] | None, width: int) -> float:
    """The converged threshold at image ``width``: the hard rule's, as the flight used it."""
    cfg = TerminationConfig(**dict(termination or {}))
    return cfg.hard_px * pixel_scale(width)


def keypoints(df: pd.DataFrame, prefix: str) -> np.ndarray:
    """(N, 4, 2) keypoints stored as columns ``{prefix}u0, {prefix}v0, ...``."""
    cols = [f"{prefix}{ax}{i}" for i in range(4) for ax in "uv"]
    return df[cols].to_numpy(float).reshape(-1, 4, 2)


def final_error(df: pd.DataFrame, window: int) -> float:
    """Median of the last ``window`` error norms; NaN if any of them was not measured."""
    if df.empty or "error_px" not in df:
        return math.nan
    e = df["error_px"].to_numpy(float)[-window:]
    return float(np.median(e)) if e.size == window and np.isfinite(e).all() else math.nan


def flight_metrics(
    df: pd.DataFrame,
    status: str,
    arrival: float,
    window: int = TerminationConfig.window,
    last_s: float = LAST_S,
) -> dict:
    """Metrics of one flight log (rows of :func:`nser.flight.loop.fly`); ``arrival`` in px at
    the log's width (:func:`arrival_px`)."""
    by_rule = status in SUCCESS
    if df.empty:
        return {
            "status": status,
            "terminated_by_rule": by_rule,
            "final_error_px": math.nan,
            "converged": None,
            "success": None if by_rule else False,
            "arrival_px": float(arrival),
            **{k: math.nan for k in METRIC_KEYS},
        }
    t = df["t"].to_numpy(float)
    tail = df[t >= t[-1] - last_s]
    kp, goal = keypoints(tail, "kp_"), keypoints(tail, "goal_")
    ok = np.isfinite(kp).all(axis=(1, 2))
    err = tail["error_px"].to_numpy(float)[ok]
    ious = [quad_iou(a, b) for a, b in zip(kp[ok], goal[ok], strict=True)]
    bious = [bbox_iou(a, b) for a, b in zip(kp[ok], goal[ok], strict=True)]
    dist = df["distance"].to_numpy(float)
    final = final_error(df, window)
    measured = bool(np.isfinite(df["error_px"].to_numpy(float)).any())
    converged = bool(final <= arrival) if measured else None  # NaN final → False
    return {
        "status": status,
        "terminated_by_rule": by_rule,
        "final_error_px": final,
        "converged": converged,
        "success": (by_rule and converged)
        if converged is not None
        else (None if by_rule else False),
        "arrival_px": float(arrival),
        "error_px": float(err.mean()) if err.size else math.nan,
        "iou": float(np.mean(ious)) if ious else math.nan,
        "iou_bbox": float(np.mean(bious)) if bious else math.nan,
        "time_s": float(t[-1] - t[0]),
        "distance_m": float(dist[-1] - dist[0]) if np.isfinite(dist).all() else math.nan,
    }


def log_metrics(
    csv: str | os.PathLike, status: str, termination: Mapping[str, Any] | None, width: int
) -> dict:
    """:func:`flight_metrics` of a flight log as written (the CSV's rounding), so a resumed suite
    and an uninterrupted one aggregate the same numbers and old summaries get today's metrics;
    ``termination`` is the flight's ``flight.termination`` config, ``width`` the image width."""
    text = Path(csv).read_text()
    df = pd.read_csv(io.StringIO(text)) if text.strip() else pd.DataFrame()
    window = TerminationConfig(**dict(termination or {})).window
    return flight_metrics(df, status, arrival_px(termination, width), int(window))


def error_source(controller: str, monitor: object | None) -> str:
    """Where a flight's error comes from: the twin's oracle monitor, else the controller's own
    perception (the teacher on the real drone); a student without a monitor has none."""
    if monitor is not None:
        return "monitor"
    return "controller" if controller == "teacher" else "none"


def _finite(values: Iterable[float | None]) -> np.ndarray:
    return np.asarray([x for x in values if x is not None and math.isfinite(x)], float)


def _mean(values: Iterable[float | None]) -> float | None:
    v = _finite(values)
    return float(v.mean()) if v.size else None


def _std(values: Iterable[float | None]) -> float | None:
    v = _finite(values)
    return float(v.std()) if v.size else None


def wilson_interval(k: int, n: int, confidence: float = CONFIDENCE) -> list[float] | None:
    """Wilson score interval of a rate k/n (good at 0 % and 100 %, unlike the normal one)."""
    if n <= 0:
        return None
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return [float(ci.low), float(ci.high)]


def bootstrap_interval(
    values: Iterable[float | None],
    confidence: float = CONFIDENCE,
    seed: int = BOOTSTRAP_SEED,
    n_resamples: int = BOOTSTRAP_RESAMPLES,
) -> list[float] | None:
    """Seeded percentile bootstrap interval of the mean of the finite values (None below 2)."""
    v = _finite(values)
    if v.size < 2:
        return None
    if np.all(v == v[0]):
        return [float(v[0]), float(v[0])]
    from scipy.stats import bootstrap

    res = bootstrap(
        (v,),
        np.mean,
        confidence_level=confidence,
        n_resamples=n_resamples,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return [float(res.confidence_interval.low), float(res.confidence_interval.high)]


def _flag(f: Mapping, key: str) -> bool | None:
    """A flight's rate flag; summaries written before ``converged`` existed have none of them."""
    if key == "terminated_by_rule":
        return bool(f.get(key, f.get("status") in SUCCESS))
    v = f.get(key)
    return None if v is None else bool(v)


def aggregate(flights: Sequence[Mapping]) -> dict:
    """Over flights: runs; for each of success / converged / terminated_by_rule its rate, count,
    judged flights and Wilson interval; each metric's mean, std and bootstrap interval; the
    status counts."""
    out: dict = {"runs": len(flights)}
    for key in RATE_KEYS:
        flags = [b for b in (_flag(f, key) for f in flights) if b is not None]
        k, n = int(sum(flags)), len(flags)
        out[f"{key}_rate"] = k / n if n else None
        out[f"{key}_count"] = k
        out[f"{key}_judged"] = n
        out[f"{key}_ci95"] = wilson_interval(k, n)
    for k in METRIC_KEYS:
        values = [f[k] for f in flights]
        out[k] = _mean(values)
        out[f"{k}_std"] = _std(values)
        out[f"{k}_ci95"] = bootstrap_interval(values)
    out["final_error_px"] = _mean(f.get("final_error_px") for f in flights)
    out["status_counts"] = dict(sorted(Counter(f["status"] for f in flights).items()))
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
        "definitions": {
            "success": "ended on a goal rule (terminated_by_rule) and converged",
            "converged": "final_error_px (median of the last flight.termination.window error "
            "norms) <= arrival_px (the hard rule's threshold: 40 px at 640 px width, scaled); "
            "error from the twin's monitor, else the teacher's own perception",
            "ci95": "95 % intervals: Wilson for rates, seeded percentile bootstrap of the mean "
            "for error_px, iou, iou_bbox, time_s, distance_m",
        },
        **extra,
    }
