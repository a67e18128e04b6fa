"""``python -m nser.generate``: fly perception flights in the twin and write runs with ground truth.

Writes one folder per run under ``<run dir>/runs/`` (format: :mod:`nser.data.runs`) and an
ultralytics ``dataset.yaml`` over them. Each run is written atomically; a re-run skips complete
runs and stops with a clear message on a damaged one. Runs are spread over worker processes.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
from omegaconf import DictConfig

from nser.core.errors import ConfigError, DataError, check_choice, check_range
from nser.core.io import atomic_dir, write_json
from nser.core.job import cli, to_container
from nser.data.runs import (
    RUN_FORMAT_VERSION,
    check_run,
    frame_name,
    spec_hash,
    write_dataset_yaml,
    write_table,
    yolo_label,
)
from nser.sim.drone import DroneParams, DroneState, KinematicDrone
from nser.sim.textures import CARPET_STYLES
from nser.sim.trajectories import TRAJECTORIES, follow, make_waypoints, reached
from nser.sim.twin import GIMBAL_RANGE_DEG, QUALITIES, Twin

log = logging.getLogger(__name__)

CONTROL_DT = 1.0 / 15.0  # processed-frame period of the paper (30 fps stream, every other frame)


def run_specs(g: Mapping) -> list[dict]:
    """The deterministic list of runs to generate: perception flights, train and val splits."""
    rng = np.random.default_rng(int(g["seed"]))
    specs = []
    for split, n in (("train", int(g["train_runs"])), ("val", int(g["val_runs"]))):
        for i in range(n):
            gimbals = list(g["gimbals"]) if split == "train" else [float(g["val_gimbal"])]
            spec = {
                "name": f"{split}_{i:04d}",
                "split": split,
                "kind": "perception",
                "seed": int(rng.integers(0, 2**31 - 1)),
                "gimbal_deg": float(gimbals[i % len(gimbals)]),
                "quality": str(list(g["qualities"])[(i // len(gimbals)) % len(g["qualities"])])
                if split == "train"
                else str(list(g["qualities"])[i % len(g["qualities"])]),
                "trajectory": str(g["trajectory"]),
                "frames": int(g["frames_per_run"]),
                "record_every": int(g["record_every"]),
                "image_format": str(g["image_format"]),
                "table_format": str(g["table_format"]),
                "randomize_carpet": bool(g.get("randomize_carpet", False)),
                "distractors": int(g.get("distractors", 0)),
            }
            specs.append(spec)
    return specs


def validate(cfg: DictConfig) -> None:
    g = cfg.generate
    for key in ("train_runs", "val_runs", "frames_per_run", "record_every", "workers"):
        if int(g[key]) < (1 if key in ("frames_per_run", "record_every", "workers") else 0):
            raise ConfigError(f"generate.{key}={g[key]!r} must be a positive integer.")
    for gd in list(g.gimbals) + [g.val_gimbal]:
        check_range("generate.gimbals", float(gd), *GIMBAL_RANGE_DEG)
    for q in g.qualities:
        check_choice("generate.qualities", q, QUALITIES)
    check_choice("generate.trajectory", g.trajectory, TRAJECTORIES)
    check_choice("generate.image_format", g.image_format, ("jpg", "png"))
    check_choice("generate.table_format", g.table_format, ("csv", "parquet"))
    check_choice("sim.carpet.style", cfg.sim.carpet.style, CARPET_STYLES)


_TWINS: dict[tuple, Twin] = {}


def _twin(sim: dict, camera: dict, quality: str, carpet: tuple | None, distractors: int) -> Twin:
    """One twin per (quality, carpet, distractors) in each worker (textures are built once)."""
    key = (quality, carpet, distractors)
    if key not in _TWINS:
        s = dict(sim)
        s["distractors"] = distractors
        if carpet is not None:
            s["carpet"] = {"style": carpet[0], "seed": carpet[1]}
        _TWINS[key] = Twin(s, camera, quality=quality)
    return _TWINS[key]


def generate_run(
    spec: dict, sim: dict, camera: dict, drone_cfg: dict, runs_dir: str, jpeg_quality: int
) -> dict:
    """Fly and record one run into ``runs_dir/<name>`` atomically; returns its statistics."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(spec["seed"])
    carpet = None
    if spec["randomize_carpet"]:
        carpet = (str(rng.choice(CARPET_STYLES)), int(rng.integers(0, 1000)))
    twin = _twin(sim, camera, spec["quality"], carpet, spec["distractors"])
    twin.set_gimbal(spec["gimbal_deg"])
    params = DroneParams(**drone_cfg)
    wps = make_waypoints(
        spec["trajectory"], rng, max(3, spec["frames"] // 6), params.altitude, spec["gimbal_deg"]
    )
    start = wps[0]
    drone = KinematicDrone(
        params, DroneState(start.x, start.y, params.altitude, start.yaw), seed=spec["seed"]
    )
    rows: list[dict[str, Any]] = []
    final = Path(runs_dir) / spec["name"]
    render_s = 0.0
    with atomic_dir(final) as tmp:
        for sub in ("images", "masks", "parts", "labels"):
            (tmp / sub).mkdir()
        wp_i, step, steps_on_wp = 1, 0, 0
        while len(rows) < spec["frames"]:
            s = drone.s
            pose = (s.x, s.y, s.yaw)
            wp = wps[wp_i % len(wps)]
            if reached(pose, wp) or steps_on_wp > 90:
                wp_i, steps_on_wp = wp_i + 1, 0
                wp = wps[wp_i % len(wps)]
            cmd = follow(pose, wp)
            if step % spec["record_every"] == 0:
                tr = time.perf_counter()
                fr = twin.render(s.x, s.y, s.z, s.yaw, rgb=True)
                render_s += time.perf_counter() - tr
                i = len(rows)
                name = frame_name(i)
                bgr = cv2.cvtColor(fr.rgb, cv2.COLOR_RGB2BGR)
                params_img = (
                    [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)]
                    if spec["image_format"] == "jpg"
                    else []
                )
                cv2.imwrite(str(tmp / "images" / f"{name}.{spec['image_format']}"), bgr, params_img)
                cv2.imwrite(str(tmp / "masks" / f"{name}.png"), fr.mask.astype(np.uint8) * 255)
                cv2.imwrite(str(tmp / "parts" / f"{name}.png"), fr.part)
                (tmp / "labels" / f"{name}.txt").write_text(yolo_label(fr.mask))
                rows.append(
                    {
                        "frame": i,
                        "t": round(s.t, 4),
                        "drone_x": s.x,
                        "drone_y": s.y,
                        "drone_z": s.z,
                        "drone_yaw": s.yaw,
                        "cam_x": fr.cam_pos[0],
                        "cam_y": fr.cam_pos[1],
                        "cam_z": fr.cam_pos[2],
                        "car_x": fr.car["x"],
                        "car_y": fr.car["y"],
                        "car_yaw": fr.car["yaw"],
                        "gimbal_deg": fr.gimbal_deg,
                        "cmd_roll": int(cmd[0]),
                        "cmd_pitch": int(cmd[1]),
                        "cmd_yaw": int(cmd[2]),
                        "car_pixels": int(fr.mask.sum()),
                        "front_pixels": int((fr.part == 1).sum()),
                        "back_pixels": int((fr.part == 2).sum()),
                    }
                )
            drone.step(cmd, CONTROL_DT)
            step += 1
            steps_on_wp += 1
        write_table(pd.DataFrame(rows), tmp, spec["table_format"])
        intr = twin.intr
        write_json(
            tmp / "meta.json",
            {
                "format_version": RUN_FORMAT_VERSION,
                "complete": True,
                "name": spec["name"],
                "split": spec["split"],
                "kind": spec["kind"],
                "spec": spec,
                "spec_hash": spec_hash(spec),
                "n_frames": len(rows),
                "image_format": spec["image_format"],
                "intrinsics": intr.to_dict(),
                "K": intr.K,
                "gimbal_deg": spec["gimbal_deg"],
                "quality": spec["quality"],
                "seed": spec["seed"],
                "start_pose": {"x": start.x, "y": start.y, "yaw_deg": math.degrees(start.yaw)},
                "altitude": params.altitude,
                "carpet": list(carpet) if carpet else dict(sim["carpet"]),
                "source": "twin",
            },
        )
    return {
        "name": spec["name"],
        "frames": len(rows),
        "seconds": time.perf_counter() - t0,
        "render_s": render_s,
    }


def _check_writable(root: Path) -> None:
    try:
        root.mkdir(parents=True, exist_ok=True)
        probe = root / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(
            f"the output folder {root} is not writable ({exc.strerror}); choose another with hydra.run.dir=DIR."
        ) from exc


def run(cfg: DictConfig, out: Path) -> dict:
    validate(cfg)
    g = cfg.generate
    _check_writable(out)
    runs_dir = out / "runs"
    runs_dir.mkdir(exist_ok=True)
    specs = run_specs(g)
    todo, skipped = [], []
    for spec in specs:
        d = runs_dir / spec["name"]
        if d.exists():
            check_run(d, spec_hash(spec))  # raises a clear DataError when damaged or stale
            skipped.append(spec["name"])
        else:
            todo.append(spec)
    sim, camera, drone_cfg = (
        to_container(cfg.sim),
        to_container(cfg.camera),
        to_container(cfg.drone),
    )
    stats: list[dict] = []
    t0 = time.perf_counter()
    total = sum(s["frames"] for s in todo)
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        disable=not g.progress,
    ) as bar:
        task = bar.add_task(f"generate {len(todo)} runs ({len(skipped)} done)", total=total)
        workers = min(int(g.workers), max(1, len(todo)))
        if workers <= 1:
            for spec in todo:
                stats.append(
                    generate_run(spec, sim, camera, drone_cfg, str(runs_dir), int(g.jpeg_quality))
                )
                bar.advance(task, spec["frames"])
        elif todo:
            with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
                futs = {
                    pool.submit(
                        generate_run, s, sim, camera, drone_cfg, str(runs_dir), int(g.jpeg_quality)
                    ): s
                    for s in todo
                }
                for fut in as_completed(futs):
                    stats.append(fut.result())
                    bar.advance(task, futs[fut]["frames"])
    wall = time.perf_counter() - t0
    train = [runs_dir / s["name"] for s in specs if s["split"] == "train"]
    val = [runs_dir / s["name"] for s in specs if s["split"] == "val"]
    ds = write_dataset_yaml(out, train, val)
    for s in specs:  # everything listed must be complete now
        check_run(runs_dir / s["name"], spec_hash(s))
    frames = sum(st["frames"] for st in stats)
    render_s = sum(st["render_s"] for st in stats)
    if not specs:
        raise DataError(
            "generate.train_runs and generate.val_runs are both 0: nothing to generate."
        )
    return {
        "runs": len(specs),
        "generated": len(todo),
        "skipped": len(skipped),
        "frames_generated": frames,
        "frames_total": sum(s["frames"] for s in specs),
        "wall_s": round(wall, 2),
        "frames_per_s": round(frames / wall, 2) if wall > 0 and frames else None,
        "render_ms_per_frame": round(1000 * render_s / frames, 2) if frames else None,
        "dataset_yaml": str(ds),
        "runs_dir": str(runs_dir),
    }


def main() -> Any:
    return cli("generate", run)


if __name__ == "__main__":
    main()
