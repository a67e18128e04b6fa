"""What the evaluation job and its merge share: the names of a suite's flight logs and the
controller's latency in the loop over them (``latency.json``)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from nser.core.io import write_json
from nser.flight.latency import suite_latency


def flight_name(pose: str, k: int) -> str:
    return f"{pose}_{k:03d}"


def write_latency(path: Path, flights_dir: Path, jobs: list[tuple[str, int]]) -> dict:
    """``latency.json``: the controller's per-frame latency in the loop (wall clock, so apart
    from the reproducible ``metrics.json``) over the suite's flight logs; returns its totals."""
    logs: dict[str, list[pd.DataFrame]] = {}
    for p, k in jobs:
        f = flights_dir / f"{flight_name(p, k)}.csv"
        try:
            df = pd.read_csv(f, usecols=lambda c: c in ("ctrl_ms", "delay_ms"))
        except pd.errors.EmptyDataError:  # a flight that logged no frame
            continue
        logs.setdefault(p, []).append(df)
    doc = suite_latency(logs)
    write_json(path, doc)
    return doc["all"]
