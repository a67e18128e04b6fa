"""``python -m nser.fly``: one closed-loop flight (``backend=twin|olympe``,
``controller=teacher|student``), with its per-frame log, goal features, summary and optional video."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import pandas as pd
from omegaconf import DictConfig

from nser.app.job import cli, to_container
from nser.core.io import atomic_write_text
from nser.flight.goal import save_goal
from nser.flight.latency import latency_summary
from nser.flight.loop import FlightOptions, fly
from nser.flight.session import build_session
from nser.report.metrics import error_source, log_metrics

log = logging.getLogger(__name__)


def run(cfg: DictConfig, out: Path) -> dict:
    c = to_container(cfg)
    s = build_session(c)
    try:
        save_goal(out / "goal.json", s.goal, s.backend.intr, s.goal_heading, source=s.goal_source)
        if c["fly"].get("capture_only"):
            return capture_summary(s, out, float(c["flight"]["gimbal_deg"]))
        res = fly(
            s.backend,
            s.controller,
            s.goal,
            c["flight"],
            str(c["fly"]["pose"]),
            int(c["fly"]["seed"]),
            FlightOptions(
                monitor=s.monitor,
                monitor_goal=s.monitor_goal,
                video=out / "flight.mp4" if c["fly"]["video"] else None,
            ),
        )
    finally:
        s.backend.close()
    df = pd.DataFrame(res.rows)
    atomic_write_text(out / "flight.csv", df.to_csv(index=False, float_format="%.6g"))
    m = log_metrics(
        out / "flight.csv", res.status, c["flight"]["termination"], s.backend.intr.width
    )
    log.info(
        "flight from %s: %s after %.1f s, error %.1f px",
        c["fly"]["pose"],
        res.status,
        m["time_s"],
        m["error_px"],
    )
    rec = getattr(s.backend, "last_recording", None)  # backend=olympe backend.record.enabled
    return {
        **({"recording": str(rec)} if rec else {}),
        "pose": c["fly"]["pose"],
        "seed": c["fly"]["seed"],
        "controller": c["controller"]["name"],
        "perception": c["perception"]["name"],
        "frames": len(df),
        "start": res.start,
        "error": res.error,
        "error_source": error_source(c["controller"]["name"], s.monitor),
        "dynamics": res.dynamics,
        "latency": latency_summary(df),
        **m,
    }


def capture_summary(s, out: Path, gimbal_deg: float) -> dict:
    """``fly.capture_only=true``: the goal features (goal.json) and, in the twin, the goal view
    with its keypoints drawn (goal.png), without flying."""
    import cv2

    from nser.core.io import atomic_write_bytes
    from nser.report.video import annotate

    if getattr(s.backend, "twin", None) is not None:
        s.backend.start("goal", seed=0, gimbal_deg=float(gimbal_deg))
        obs = s.backend.observe(rgb=True)
        row = {"t": 0.0, "error_px": 0.0, "cmd_roll": 0, "cmd_pitch": 0, "cmd_yaw": 0}
        ok, png = cv2.imencode(".png", annotate(obs.rgb, s.goal, s.goal, row))
        if ok:
            atomic_write_bytes(out / "goal.png", png.tobytes())
    log.info("goal features from %s: %s", s.goal_source, s.goal.round(1).tolist())
    return {"goal_json": str(out / "goal.json"), "points": s.goal.tolist(), "source": s.goal_source}


def main() -> Any:
    return cli("fly", run)


if __name__ == "__main__":
    main()
