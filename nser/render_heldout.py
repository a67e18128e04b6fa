"""``python -m nser.render_heldout``: held-out frames of the twin's scene rendered by Blender Cycles.

Training only ever sees frames that pybullet and the twin's room renderer made. This job renders
the same scene description (the twin's car, room, ceiling light and camera, from the ``sim`` and
``camera`` groups) with a different engine, path-traced, with a carpet no twin generator makes,
from drone poses of the flight envelope (approach paths from the 8 start poses to the goal, at
the flight altitude and gimbal). Ground truth comes from Blender's own passes: the car mask from
the object index, the front/back part map from the depth. The frames are written as one run
folder of the project's format (``<dir>/runs/<name>``, ``source: blender`` in its meta) for the
perception evaluation. Needs Blender's ``bpy`` (docs/second_renderer.md); an interrupted job
resumes from the frames already rendered.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from nser.app.job import cli, to_container
from nser.core.errors import ConfigError, check_choice, check_range
from nser.core.io import atomic_dir, atomic_write_text, write_json
from nser.data.runs import RunWriter, check_run, spec_hash
from nser.geometry.split import PART_LABELS, part_map_as
from nser.render.blender import CARPETS, Camera, render, scene_description, worker_command
from nser.render.compare import twin_agreement, write_png
from nser.render.geometry import envelope_views
from nser.sim.twin import GIMBAL_RANGE_DEG, QUALITIES, Twin

log = logging.getLogger(__name__)

RENDERER = "blender-cycles"
SETTINGS = ("samples", "denoise", "threads", "seed", "max_bounces", "view_transform", "exposure")
LOOK = ("carpet", "carpet_colors", "light_power_w", "light_size_m", "sky_strength", "sky_color")


def validate(r: DictConfig) -> None:
    for key in ("frames", "paths", "samples"):
        v = r[key]
        if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
            raise ConfigError(f"render_heldout.{key}={v!r} must be an integer >= 1.")
    check_range("render_heldout.gimbal_deg", float(r.gimbal_deg), *GIMBAL_RANGE_DEG)
    check_choice("render_heldout.quality", r.quality, QUALITIES)
    check_choice("render_heldout.carpet", r.carpet, CARPETS)
    check_choice("render_heldout.image_format", r.image_format, ("jpg", "png"))
    if float(r.altitude_std) < 0:
        raise ConfigError(f"render_heldout.altitude_std={r.altitude_std!r} must be >= 0.")


def _row(i: int, pose: tuple, cam: Camera, car: dict, gimbal: float) -> dict[str, Any]:
    return {
        "t": round(i / 15.0, 4),
        "drone_x": pose[0],
        "drone_y": pose[1],
        "drone_z": pose[2],
        "drone_yaw": pose[3],
        "cam_x": cam.cam_pos[0],
        "cam_y": cam.cam_pos[1],
        "cam_z": cam.cam_pos[2],
        "car_x": car["x"],
        "car_y": car["y"],
        "car_yaw": car["yaw"],
        "gimbal_deg": gimbal,
    }


def heldout_spec(cfg: DictConfig) -> tuple[dict, dict, dict]:
    """What the run folder must match (``spec``), the worker's render ``settings`` and the
    scene's ``look`` options, from the job's config."""
    r = cfg.render_heldout
    sim, camera = to_container(cfg.sim), to_container(cfg.camera)
    altitude = float(r.altitude if r.altitude is not None else cfg.drone.altitude)
    rc = to_container(r)
    settings = {k: rc[k] for k in SETTINGS}
    look = {k: rc[k] for k in LOOK}
    spec = {
        "renderer": RENDERER,
        "frames": int(r.frames),
        "paths": int(r.paths),
        "seed": int(r.seed),
        "gimbal_deg": float(r.gimbal_deg),
        "altitude": altitude,
        "altitude_std": float(r.altitude_std),
        "quality": str(r.quality),
        "image_format": str(r.image_format),
        "settings": settings,
        "look": look,
        "sim": sim,
        "camera": camera,
    }
    return spec, settings, look


def run(cfg: DictConfig, out: Path) -> dict:
    r = cfg.render_heldout
    validate(r)
    spec, settings, look = heldout_spec(cfg)
    sim, camera, altitude = spec["sim"], spec["camera"], spec["altitude"]
    starts = [
        (float(p["x"]), float(p["y"]), math.radians(float(p["yaw_deg"])))
        for p in sim["poses"].values()
    ]
    g = sim["goal"]
    goal = (float(g["x"]), float(g["y"]), math.radians(float(g["yaw_deg"])))
    final = out / "runs" / str(r.name)
    twin = Twin(sim, camera, quality=str(r.quality))
    try:
        twin.set_gimbal(float(r.gimbal_deg))
        if final.exists():
            meta = check_run(final, spec_hash(spec))  # a clear DataError when damaged or stale
            log.info("%s is complete; nothing to render", final)
            stats = {"run_dir": str(final), "frames": meta["n_frames"], "rendered": 0}
        else:
            rng = np.random.default_rng(int(r.seed))
            poses = envelope_views(
                rng, int(r.frames), int(r.paths), starts, goal, altitude, float(r.altitude_std)
            )
            stats = _render_run(r, twin, poses, spec, settings, look, out, final)
        if r.compare_twin and not (out / "twin_agreement.json").is_file():
            summary, sheet = twin_agreement(twin, final, int(r.sheet_frames))
            write_json(out / "twin_agreement.json", summary)
            write_png(out / "twin_vs_blender.png", sheet)
            log.info(
                "Blender vs twin ground truth: mask IoU %.3f (min %.3f), part agreement %.3f",
                summary["mask_iou"]["mean"] or 0.0,
                summary["mask_iou"]["min"] or 0.0,
                summary["part_agreement"]["mean"] or 0.0,
            )
            stats["twin_mask_iou"] = summary["mask_iou"]["mean"]
            stats["twin_part_agreement"] = summary["part_agreement"]["mean"]
    finally:
        twin.close()
    return stats


def _render_run(
    r: DictConfig,
    twin: Twin,
    poses: list[tuple[float, float, float, float]],
    spec: dict,
    settings: dict,
    look: dict,
    out: Path,
    final: Path,
) -> dict:
    """Render ``poses`` with Blender and write the run folder ``final`` atomically."""
    cmd = worker_command(r.python)  # fail early with the install hint
    t0 = time.perf_counter()
    if twin.intr.lens is not None:
        log.warning("camera lens distortion is not rendered: Blender frames are the ideal pinhole")
    cams = [Camera(f"{i:06d}", twin.intr, *twin.camera_pose(*p)) for i, p in enumerate(poses)]
    work = out / "blender"
    _claim(work, spec_hash(spec))
    scene = scene_description(twin, look, work)
    settings = {**settings, "near": twin.near, "far": twin.far}
    car = twin.car
    labels, pitch = str(spec["sim"].get("part_labels", PART_LABELS[0])), math.radians(r.gimbal_deg)
    pinhole = dataclasses.replace(twin.intr, lens=None)  # what Blender renders
    with atomic_dir(final) as tmp:
        writer = RunWriter(tmp, str(r.image_format), int(r.jpeg_quality))
        frames = render(scene, cams, settings, work, car["yaw"], python=r.python)
        for i, (pose, cam, fr) in enumerate(zip(poses, cams, frames, strict=True)):
            part = part_map_as(fr.part, labels, pinhole, pose[3], pitch, car["yaw"])
            writer.add(fr.rgb, part, _row(i, pose, cam, car, float(r.gimbal_deg)))
        wall = time.perf_counter() - t0
        writer.finish(
            {
                "name": str(r.name),
                "split": "heldout",
                "kind": "heldout",
                "source": "blender",
                "renderer": {"engine": RENDERER, "command": cmd, **settings, **look},
                "spec": spec,
                "spec_hash": spec_hash(spec),
                "intrinsics": twin.intr.to_dict(),
                "K": twin.intr.K,
                "gimbal_deg": float(r.gimbal_deg),
                "quality": str(r.quality),
                "seed": int(r.seed),
                "altitude": float(spec["altitude"]),
            },
            "csv",
        )
    times = _frame_times(work / "frames")
    stats = {
        "run_dir": str(final),
        "frames": len(writer.rows),
        "rendered": len(times),
        "wall_s": round(wall, 2),
        "s_per_frame": round(float(np.mean(times)), 3) if times else None,
        "car_frames": int(sum(1 for row in writer.rows if row.get("car_pixels", 0) > 0)),
    }
    write_json(out / "render_stats.json", stats)
    return stats


def _claim(work: Path, digest: str) -> None:
    """Frames left in ``work`` by an interrupted job are reused only for the same spec."""
    stamp = work / "spec_hash.txt"
    frames = work / "frames"
    if frames.is_dir() and (not stamp.is_file() or stamp.read_text().strip() != digest):
        log.info("%s holds frames of another configuration: rendering afresh", frames)
        shutil.rmtree(frames)
        (work / "worker.log").unlink(missing_ok=True)
    atomic_write_text(stamp, digest + "\n")


def _frame_times(frames_dir: Path) -> list[float]:
    """Seconds per frame the worker printed (appended to ``worker.log`` by every render)."""
    log_path = frames_dir.parent / "worker.log"
    if not log_path.is_file():
        return []
    return [
        float(ln.split()[2]) for ln in log_path.read_text().splitlines() if ln.startswith("frame ")
    ]


def main() -> Any:
    return cli("render_heldout", run)


if __name__ == "__main__":
    main()
