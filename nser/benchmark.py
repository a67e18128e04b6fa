"""``python -m nser.benchmark``: timing jobs, selected by ``benchmark=``.

- ``benchmark=render``: frames/s of the twin at the configured resolution for each render quality,
  with RGB (room + objects) and ground truth only (objects), over the same poses.

Writes ``benchmark.json`` (DESIGN §6 layout: per evaluator avg/std/median/min/max ms and fps, plus
the machine and the device).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from nser.core.errors import check_choice
from nser.core.io import write_json
from nser.core.job import cli, machine_info, to_container

MODES = ("render",)


def latency_stats(times_s: list[float] | np.ndarray) -> dict[str, float]:
    """avg/std/median/min/max in ms and fps of per-frame times (seconds)."""
    t = np.asarray(times_s, float) * 1000.0
    return {
        "avg_ms": round(float(t.mean()), 3),
        "std_ms": round(float(t.std()), 3),
        "median_ms": round(float(np.median(t)), 3),
        "min_ms": round(float(t.min()), 3),
        "max_ms": round(float(t.max()), 3),
        "fps": round(1000.0 / float(t.mean()), 2),
        "n": int(t.size),
    }


def bench_render(cfg: DictConfig) -> dict[str, Any]:
    from nser.sim.poses import Pose2D
    from nser.sim.twin import Twin

    b = cfg.benchmark
    sim, camera = to_container(cfg.sim), to_container(cfg.camera)
    poses = [Pose2D.from_cfg(p) for p in sim["poses"].values()] + [Pose2D.from_cfg(sim["goal"])]
    alt = float(cfg.drone.altitude)
    results: dict[str, Any] = {}
    for renderer, quality in [(r, q) for r in b.get("renderers", ["tiny"]) for q in b.qualities]:
        twin = Twin(dict(sim, renderer=renderer), camera, quality=quality)
        try:
            for rgb in (True, False):
                name = f"twin_{quality}_{'rgb' if rgb else 'gt_only'}" + (
                    "" if renderer == "tiny" else f"_{renderer}"
                )
                for p in poses[: int(b.warmup)]:
                    twin.render(p.x, p.y, alt, p.yaw, rgb=rgb)
                times = []
                for i in range(int(b.frames)):
                    p = poses[i % len(poses)]
                    t0 = time.perf_counter()
                    twin.render(p.x, p.y, alt, p.yaw + 0.01 * math.sin(i), rgb=rgb)
                    times.append(time.perf_counter() - t0)
                results[name] = latency_stats(times)
        finally:
            twin.close()
    return results


def run(cfg: DictConfig, out: Path) -> dict:
    mode = str(cfg.benchmark.mode)
    check_choice("benchmark.mode", mode, MODES)
    evaluators = bench_render(cfg)
    doc = {
        "mode": mode,
        "resolution": [int(cfg.camera.width), int(cfg.camera.height)],
        "device": "cpu",
        "machine": machine_info(),
        "evaluators": evaluators,
    }
    write_json(out / "benchmark.json", doc)
    return {"benchmark_json": str(out / "benchmark.json"), "evaluators": evaluators}


def main() -> Any:
    return cli("benchmark", run)


if __name__ == "__main__":
    main()
