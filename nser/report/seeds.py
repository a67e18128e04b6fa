"""Figures over training seeds: each seed's evaluation beside the mean ± sd across seeds.

One training run per recipe cannot tell a real difference from the spread of the training
itself; the pipeline with ``pipeline.seeds=[0,1,2]`` trains and evaluates the learned parts once
per seed and summarises them here (the 95 % intervals of each ``metrics.json`` describe the
spread over flights of one model, the sd here the spread over trainings).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

# (metrics.json key in "mean", column title, factor for display, decimals)
SEED_METRICS: tuple[tuple[str, str, float, int], ...] = (
    ("success_rate", "Success %", 100.0, 1),
    ("converged_rate", "Converged %", 100.0, 1),
    ("error_px", "Error (px)", 1.0, 1),
    ("iou_bbox", "IoU box", 1.0, 3),
    ("iou", "IoU quad", 1.0, 3),
    ("time_s", "Time (s)", 1.0, 1),
    ("distance_m", "Distance (m)", 1.0, 2),
)


def across_seeds(values: Sequence[float | None]) -> dict[str, Any]:
    """Mean and sample standard deviation (ddof = 1) of the finite values; sd is None below 2."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    return {
        "n": int(v.size),
        "mean": float(v.mean()) if v.size else None,
        "sd": float(v.std(ddof=1)) if v.size > 1 else None,
    }


def seeds_summary(by_seed: Mapping[int, Mapping[str, Mapping]]) -> dict[str, dict[str, Any]]:
    """``by_seed[seed][method]`` = a ``metrics.json`` document → per method and metric: the
    per-seed values and their mean ± sd (methods missing for a seed are left out there)."""
    methods = list(dict.fromkeys(m for docs in by_seed.values() for m in docs))
    out: dict[str, dict[str, Any]] = {}
    for method in methods:
        docs = {s: d[method] for s, d in by_seed.items() if method in d}
        entry: dict[str, Any] = {"seeds": list(docs)}
        for key, *_ in SEED_METRICS:
            per = {s: d["mean"].get(key) for s, d in docs.items()}
            ci_key = f"{key.removesuffix('_rate')}_ci95"  # success_rate → success_ci95
            ci = {s: d["mean"].get(ci_key) for s, d in docs.items()}
            entry[key] = {"per_seed": per, "per_seed_ci95": ci, **across_seeds(list(per.values()))}
        out[method] = entry
    return out


def _num(x: float | None, factor: float, nd: int) -> str:
    return "–" if x is None else f"{factor * x:.{nd}f}"


def _cell(x: float | None, ci: Sequence[float] | None, factor: float, nd: int) -> str:
    """``14.1 [13.7, 14.4]``: a seed's value and its 95 % interval over flights, when known."""
    if x is None or not ci or any(c is None for c in ci):
        return _num(x, factor, nd)
    return f"{_num(x, factor, nd)} [{_num(ci[0], factor, nd)}, {_num(ci[1], factor, nd)}]"


def seeds_table(summary: Mapping[str, Mapping[str, Any]], intervals: bool = True) -> str:
    """Markdown: per method, one row per seed (with its 95 % intervals over flights where the
    ``metrics.json`` has them and ``intervals``) and a ``mean ± sd`` row over seeds."""
    head = " | ".join(title for _, title, _, _ in SEED_METRICS)
    lines = [
        f"| Method | Seed | {head} |",
        "| --- | --- |" + " --- |" * len(SEED_METRICS),
    ]
    for method, entry in summary.items():
        for s in entry["seeds"]:
            cells = [
                _cell(
                    entry[k]["per_seed"][s],
                    entry[k].get("per_seed_ci95", {}).get(s) if intervals else None,
                    f,
                    nd,
                )
                for k, _, f, nd in SEED_METRICS
            ]
            lines.append(f"| {method} | {s} | " + " | ".join(cells) + " |")
        cells = []
        for k, _, f, nd in SEED_METRICS:
            m = entry[k]
            sd = "" if m["sd"] is None else f" ± {_num(m['sd'], f, nd)}"
            cells.append(f"**{_num(m['mean'], f, nd)}{sd}**")
        lines.append(
            f"| {method} | mean ± sd ({len(entry['seeds'])}) | " + " | ".join(cells) + " |"
        )
    return "\n".join(lines) + "\n"
