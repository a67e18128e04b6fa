"""``python -m nser.fly``: one closed-loop flight (``backend=twin|olympe``,
``controller=teacher|student``), with its per-frame log, goal features, summary and optional video."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import pandas as pd
from omegaconf import DictConfig

from nser.core.io import atomic_write_text
from nser.core.job import cli, to_container
from nser.flight.goal import save_goal
from nser.flight.loop import fly
from nser.flight.session import build_session
from nser.report.metrics import flight_metrics

log = logging.getLogger(__name__)


def run(cfg: DictConfig, out: Path) -> dict:
    c = to_container(cfg)
    s = build_session(c)
    try:
        save_goal(out / "goal.json", s.goal, s.backend.intr, source=s.goal_source)
        res = fly(
            s.backend,
            s.controller,
            s.goal,
            c["flight"],
            str(c["fly"]["pose"]),
            int(c["fly"]["seed"]),
            monitor=s.monitor,
            video=out / "flight.mp4" if c["fly"]["video"] else None,
        )
    finally:
        s.backend.close()
    df = pd.DataFrame(res.rows)
    atomic_write_text(out / "flight.csv", df.to_csv(index=False, float_format="%.6g"))
    m = flight_metrics(df, res.status)
    log.info(
        "flight from %s: %s after %.1f s, error %.1f px",
        c["fly"]["pose"],
        res.status,
        m["time_s"],
        m["error_px"],
    )
    return {
        "pose": c["fly"]["pose"],
        "seed": c["fly"]["seed"],
        "controller": c["controller"]["name"],
        "perception": c["perception"]["name"],
        "frames": len(df),
        "start": res.start,
        "error": res.error,
        **m,
    }


def main() -> Any:
    return cli("fly", run)


if __name__ == "__main__":
    main()
