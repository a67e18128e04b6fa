"""``python -m nser.benchmark``: timing jobs, selected by ``benchmark=``.

- ``benchmark=latency`` (default): paper Table 4 — per-frame latency of the teacher paths and the
  students over the same 640×360 twin frames, 30 trials after warm-up, on the CPU and on CUDA
  when present, with parameters, FLOPs and peak memory (:mod:`nser.app.perf`).
  Then the closed-loop evaluation throughput (``benchmark.throughput``): twin flights per
  minute and simulated seconds per wall second for the oracle teacher, the learned teacher
  and the student.
- ``benchmark=render``: frames/s of the twin at the configured resolution for each render quality,
  with RGB (room + objects) and ground truth only (objects), over the same poses.

Writes ``benchmark.json`` (the layout of docs/benchmark.md: per evaluator avg/std/median/min/max ms and fps,
params and GFLOPs, plus the machine and the device) and, for latency, ``latency.md`` (Table 4).
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from nser.app.job import cli, machine_info, to_container
from nser.app.perf import latency_stats
from nser.core.errors import NserError, check_choice, check_range
from nser.core.io import atomic_write_text, write_json

MODES = ("latency", "render")
log = logging.getLogger("nser")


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


def bench_latency(cfg: DictConfig, out: Path) -> dict[str, Any]:
    """Table 4: every evaluator over the same frames, per device (see :mod:`nser.app.perf`)."""
    import torch

    from nser.app import perf

    b = cfg.benchmark
    check_range("benchmark.trials", int(b.trials), 1, 10_000)
    check_range("benchmark.warmup", int(b.warmup), 0, 1000)
    names = [str(n) for n in b.evaluators]
    for n in names:
        check_choice("benchmark.evaluators[]", n, perf.EVALUATORS)
    devices, skipped = perf.devices_to_run([str(d) for d in b.devices])
    gimbal = float(b.gimbal_deg)
    frames, goal, intr = perf.render_frames(
        to_container(cfg.sim),
        to_container(cfg.camera),
        float(cfg.drone.altitude),
        gimbal,
        str(b.quality),
    )
    frames = frames[: int(b.frames)] if b.frames else frames
    ctx = {
        "weights": to_container(b.weights),
        "intr": intr,
        "goal": goal,
        "controller": to_container(cfg.controller),
        "altitude": float(cfg.drone.altitude),
        "gimbal_deg": gimbal,
        "threads": b.threads,
        "sim": to_container(cfg.sim),
        "camera": to_container(cfg.camera),
        "quality": str(b.quality),
        "calibration_frames": int(b.get("calibration_frames", 64)),
    }
    results: dict[str, Any] = {}
    by_device: dict[str, dict[str, Any]] = {}
    for device in devices:
        dev = "cuda:0" if device == "cuda" else "cpu"
        for name in names:
            if not perf.runs_on(name, device):
                continue
            key = name if device == "cpu" else f"{name}@cuda"
            args = (name, ctx, frames, dev, int(b.trials), int(b.warmup), str(out))
            log.info("benchmark %s on %s (%d frames × %d trials)", name, dev, len(frames), b.trials)
            res = (
                perf.run_isolated(perf.time_evaluator, *args)
                if b.isolate
                else (perf.time_evaluator(*args))
            )
            results[key] = res
            by_device.setdefault(device, {})[name] = res
            log.info("  %s: %.1f ms (%.1f fps)", key, res["avg_ms"], res["fps"])
    return {
        "evaluators": results,
        "speedups": {d: perf.speedups(r) for d, r in by_device.items()},
        "skipped_devices": skipped,
        "frames": [f.name for f in frames],
        "trials": int(b.trials),
        "warmup_passes": int(b.warmup),
        "cuda": torch.cuda.get_device_name(0) if "cuda" in devices else None,
    }


def bench_throughput(cfg: DictConfig, out: Path) -> dict[str, Any]:
    """Closed-loop evaluation throughput per controller (``benchmark.throughput``), each in its
    own process like the latency rows."""
    from nser.app import perf

    tp = to_container(cfg.benchmark.get("throughput") or {})
    kinds = [str(k) for k in tp.get("controllers") or []]
    if not kinds or int(tp.get("flights", 0)) < 1:
        return {}
    check_range("benchmark.throughput.flights", int(tp["flights"]), 1, 10_000)
    check_range("benchmark.throughput.timeout_s", float(tp["timeout_s"]), 1.0, 600.0)
    keys = ("sim", "camera", "drone", "backend", "flight", "controller", "perception")
    base = {k: to_container(cfg[k]) for k in keys}
    rows: dict[str, Any] = {}
    for kind in kinds:
        check_choice("benchmark.throughput.controllers[]", kind, perf.THROUGHPUT)
        log.info("throughput: %s, %d flights", kind, tp["flights"])
        args = (kind, base, tp, str(out))
        fn = perf.time_flights
        try:
            rows[kind] = perf.run_isolated(fn, *args) if cfg.benchmark.isolate else fn(*args)
        except NserError as exc:  # e.g. weights that do not find the car: the other rows go on
            log.error("throughput %s failed: %s", kind, exc)
            rows[kind] = {"error": str(exc)}
            continue
        r = rows[kind]
        log.info(
            "  %s: %.2f flights/min, %.2f sim s / wall s",
            kind,
            r["flights_per_min"],
            r["sim_s_per_wall_s"],
        )
    return rows


def run(cfg: DictConfig, out: Path) -> dict:
    mode = str(cfg.benchmark.mode)
    check_choice("benchmark.mode", mode, MODES)
    doc: dict[str, Any] = {
        "mode": mode,
        "resolution": [int(cfg.camera.width), int(cfg.camera.height)],
        "device": "cpu",
        "machine": machine_info(),
    }
    if mode == "render":
        doc["evaluators"] = bench_render(cfg)
    else:
        doc.update(bench_latency(cfg, out))
        if doc["cuda"]:
            doc["device"] = f"cpu + cuda ({doc['cuda']})"
        # the latency rows are on disk before the flights start (those take minutes, and a
        # failure there must not lose them)
        write_json(out / "benchmark.json", doc)
        doc["throughput"] = bench_throughput(cfg, out)
        from nser.report.tables import table4

        table = table4(doc)
        atomic_write_text(out / "latency.md", table)
        print(table)  # every row side by side, also on the terminal
    write_json(out / "benchmark.json", doc)
    summary = {"benchmark_json": str(out / "benchmark.json"), "evaluators": doc["evaluators"]}
    if "speedups" in doc:
        summary["speedups"] = doc["speedups"]
    if doc.get("throughput"):
        summary["throughput"] = doc["throughput"]
    return summary


def main() -> Any:
    return cli("benchmark", run)


if __name__ == "__main__":
    main()
