"""``python -m nser.generate``: fly perception flights in the twin and write runs with ground truth.

Writes one folder per run under ``<run dir>/runs/`` (format: :mod:`nser.data.runs`) and an
ultralytics ``dataset.yaml`` over them. Each run is written atomically; a re-run skips complete
runs of the same configuration (spec and :func:`config_material`), regenerates damaged ones
(said in the log) and refuses a folder made with another configuration. Runs are spread over
worker processes.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from nser.app.job import cli, parallel, to_container
from nser.core.errors import ConfigError, DataError
from nser.core.io import atomic_dir, remove_stale_temporaries
from nser.core.resume import config_key, identify_files, without_unkeyed
from nser.data.runs import (
    RUN_FORMAT_VERSION,
    DamagedRunError,
    RunWriter,
    check_run,
    spec_hash,
    write_dataset_yaml,
)
from nser.flight.dagger import DaggerConfig, DaggerPilot
from nser.flight.disturbance import CommandDisturbance, DisturbanceConfig
from nser.sim.drone import DroneParams, DroneState, KinematicDrone
from nser.sim.textures import CARPET_STYLES
from nser.sim.trajectories import follow, make_waypoints, reached
from nser.sim.twin import Twin, check_scene, run_scene

log = logging.getLogger(__name__)

CONTROL_DT = 1.0 / 15.0  # processed-frame period of the paper (30 fps stream, every other frame)


def teacher_specs(g: Mapping, t: Mapping) -> list[dict]:
    """Teacher flights: ``runs_per_pose`` jittered runs from each start pose, cycling gimbals and
    render qualities; the last ``val_runs_per_pose`` runs of each pose form the val split."""
    from nser.sim.poses import run_seed

    specs = []
    n, n_val = int(t["runs_per_pose"]), int(t.get("val_runs_per_pose", 0))
    dist = DisturbanceConfig.from_config(t.get("disturbance"))
    dagger = DaggerConfig.from_config(t.get("dagger"))
    if dagger.active:
        from nser.deploy.runtime import file_key

        if not Path(str(dagger.student)).is_file():
            raise DataError(
                f"generate.teacher.dagger.student={dagger.student} does not exist; give the "
                "best_checkpoint of a student trained with `python -m nser.train "
                "experiment=student_pretrain_sim` (its summary.json), or null for teacher flights."
            )
        dagger_spec = {
            "student": str(dagger.student),
            "student_key": file_key(dagger.student),  # a new student makes new runs
            "beta": dagger.beta,
            "hold_steps": dagger.hold_steps,
        }
    every = int(t.get("record_every", 1))  # (types and ranges: nser.app.schema, at job start)
    for pose in t["poses"]:
        for k in range(n):
            spec = {
                "name": f"teacher_{pose}_{k:03d}",
                "split": "val" if k >= n - n_val else "train",
                "kind": "teacher",
                "pose": str(pose),
                "seed": run_seed(int(g["seed"]), str(pose), k),
                "gimbal_deg": float(list(t["gimbals"])[k % len(t["gimbals"])]),
                "quality": str(list(t["qualities"])[k % len(t["qualities"])]),
                "image_format": str(g["image_format"]),
                "table_format": str(g["table_format"]),
                "randomize_carpet": bool(g.get("randomize_carpet", False)),
                "distractors": int(g.get("distractors", 0)),
            }
            if dist.active and spec["split"] == "train":  # (clean runs keep their old hashes)
                spec["disturbance"] = {"std": list(dist.std), "hold_steps": dist.hold_steps}
            if every != 1:  # (as above: runs recording every frame keep their hashes)
                spec["record_every"] = every
            if dagger.active:  # train and val runs alike: the val split scores the same states
                spec["dagger"] = dagger_spec
            specs.append(spec)
    return specs


def run_specs(g: Mapping, sim: Mapping | None = None) -> list[dict]:
    """The deterministic list of runs to generate: perception flights, train and val splits
    (``sim``: its start poses and goal, for ``trajectory=envelope``)."""
    rng = np.random.default_rng(int(g["seed"]))
    envelope = {}
    if str(g["trajectory"]) == "envelope":
        if sim is None:
            raise ConfigError("generate.trajectory=envelope needs the sim's poses and goal.")
        envelope = {
            "starts": [
                [float(p["x"]), float(p["y"]), math.radians(float(p["yaw_deg"]))]
                for p in sim["poses"].values()
            ],
            "goal": [
                float(sim["goal"]["x"]),
                float(sim["goal"]["y"]),
                math.radians(float(sim["goal"]["yaw_deg"])),
            ],
        }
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
                **envelope,
            }
            specs.append(spec)
    return specs


def config_material(jobcfg: Mapping[str, Any], teacher: bool, jpeg_quality: int) -> dict:
    """What shapes a run's frames beyond its spec: the sim, camera and drone (and for teacher
    flights the controller, perception and flight loop; files by content), the jpeg quality and
    the run format. A run folder made with other values is stale (never mixed in)."""
    groups = ("sim", "camera", "drone") + (
        ("controller", "perception", "flight") if teacher else ()
    )
    return identify_files(
        {
            **without_unkeyed({g: jobcfg.get(g) for g in groups}),
            "jpeg_quality": int(jpeg_quality),
            "run_format": RUN_FORMAT_VERSION,
        }
    )


# Twins kept per worker. Fixed scenes need one per quality; a randomised scene is its own twin
# for each run, and an unbounded cache held a pybullet world per run (≈ 60 MB each: 60 runs of
# sim=twin_random grew one worker to 5.2 GB, 1.6 GB with the bound).
MAX_TWINS = 4
_TWINS: OrderedDict[tuple, Twin] = OrderedDict()


def _twin(sim: dict, camera: dict, quality: str, carpet: tuple | None, distractors: int) -> Twin:
    """The twin of (sim, camera, quality, carpet, distractors) in this worker, built once and
    kept among the last :data:`MAX_TWINS` used (textures are built once per twin); the one
    used longest ago is closed when another is needed."""
    key = (config_key({"sim": sim, "camera": camera}), quality, carpet, distractors)
    if key in _TWINS:
        _TWINS.move_to_end(key)
        return _TWINS[key]
    while len(_TWINS) >= MAX_TWINS:
        _TWINS.popitem(last=False)[1].close()
    _TWINS[key] = Twin(run_scene(sim, carpet, distractors), camera, quality=quality)
    return _TWINS[key]


def _perception_flight(
    spec: dict, twin: Twin, params: DroneParams, rng: np.random.Generator, writer: RunWriter
) -> dict:
    """A scripted / randomised flight around the car, recorded every ``record_every`` steps."""
    wps = make_waypoints(
        spec["trajectory"],
        rng,
        max(3, spec["frames"] // 6),
        params.altitude,
        spec["gimbal_deg"],
        starts=[tuple(p) for p in spec.get("starts", ())],
        goal=tuple(spec["goal"]) if "goal" in spec else None,
    )
    start = wps[0]
    drone = KinematicDrone(
        params, DroneState(start.x, start.y, params.altitude, start.yaw), seed=spec["seed"]
    )
    wp_i, step, steps_on_wp = 1, 0, 0
    while len(writer.rows) < spec["frames"]:
        s = drone.s
        pose = (s.x, s.y, s.yaw)
        wp = wps[wp_i % len(wps)]
        if reached(pose, wp) or steps_on_wp > 90:
            wp_i, steps_on_wp = wp_i + 1, 0
            wp = wps[wp_i % len(wps)]
        cmd = follow(pose, wp)
        if step % spec["record_every"] == 0:
            fr = twin.render(s.x, s.y, s.z, s.yaw, rgb=True)
            writer.add(fr.rgb, fr.part, _row(s.t, fr, cmd))
        drone.step(cmd, CONTROL_DT)
        step += 1
        steps_on_wp += 1
    return {"start_pose": {"x": start.x, "y": start.y, "yaw_deg": math.degrees(start.yaw)}}


def _row(t: float, fr, cmd) -> dict[str, Any]:
    return {
        "t": round(t, 4),
        "drone_x": fr.drone["x"],
        "drone_y": fr.drone["y"],
        "drone_z": fr.drone["z"],
        "drone_yaw": fr.drone["yaw"],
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
    }


_GOALS: dict[tuple, np.ndarray] = {}


def _teacher_flight(spec: dict, twin: Twin, cfg: dict, writer: RunWriter) -> dict:
    """A closed-loop teacher flight from a start pose; every processed frame and command recorded
    (with ``spec["dagger"]``: flown by the teacher–student mixture, :mod:`nser.flight.dagger`)."""
    from nser.flight.backends import TwinBackend
    from nser.flight.controllers import TeacherController, build_perception, goal_heading
    from nser.flight.goal import capture_goal_view
    from nser.flight.loop import FlightOptions, fly

    backend = TwinBackend(cfg["sim"], cfg["camera"], cfg["drone"], twin=twin)
    perception = build_perception(cfg["perception"], twin.intr)
    # one goal per scene: a randomised scene (sim=twin_random) is a new car and room each run
    key = (
        config_key({g: cfg[g] for g in ("sim", "camera", "drone", "perception")}),
        config_key(twin.describe()),
        spec["gimbal_deg"],
        spec["quality"],
    )
    if key not in _GOALS:
        view = capture_goal_view(backend, perception, spec["gimbal_deg"])
        front = goal_heading(view.points, twin.intr, view.yaw, spec["gimbal_deg"])
        _GOALS[key] = (view.points, front)  # the heading: that of nser.label's goal capture
    goal, heading = _GOALS[key]
    ctrl = TeacherController(
        perception,
        twin.intr,
        goal,
        cfg["controller"],
        float(cfg["drone"]["altitude"]),
        spec["gimbal_deg"],
    )
    flight = dict(cfg["flight"], gimbal_deg=spec["gimbal_deg"])

    def record(obs, d, row) -> None:
        fr = backend.frame
        r = _row(obs.t, fr, d.pcmd)
        r.update(
            {
                "valid": bool(d.valid),
                "error_px": row["ctrl_error_px"],
                **{k: row[k] for k in row if k.startswith(("kp_", "goal_", "sent_"))},
            }
        )
        writer.add(fr.rgb, fr.part, r)

    dist = DisturbanceConfig.from_config(spec.get("disturbance"))
    noise = CommandDisturbance(dist, spec["seed"] + 1) if dist.active else None
    pilot, disturbance = ctrl, noise
    if spec.get("dagger"):
        pilot = _dagger_pilot(ctrl, spec["dagger"], twin, spec["seed"] + 2, heading)
        disturbance = pilot.sent if noise is None else lambda p: noise(pilot.sent(p))
    res = fly(
        backend,
        pilot,
        goal,
        flight,
        spec["pose"],
        spec["seed"],
        FlightOptions(
            on_frame=record,
            record_rgb=True,
            disturbance=disturbance,
            record_every=int(spec.get("record_every", 1)),
        ),
    )
    st = res.start
    return {
        "start_pose": {"x": st["x"], "y": st["y"], "yaw_deg": math.degrees(st["yaw"])},
        "status": res.status,
        "goal_points": goal.tolist(),
        "controller": cfg["controller"]["name"],
        "perception": cfg["perception"]["name"],
        "dynamics": res.dynamics,  # the run's drone response and command latency
    }


_STUDENTS: dict[str, Any] = {}


def _dagger_pilot(
    teacher: Any, d: dict, twin: Twin, seed: int, heading: float | None = None
) -> DaggerPilot:
    """The teacher–student mixture of a DAgger run; the student in fp32 torch (exact and
    deterministic), loaded once per worker; ``heading``: the car's, for a student told it."""
    from nser.flight.student_controller import StudentController

    key = d["student_key"]
    if key not in _STUDENTS:
        _STUDENTS[key] = StudentController.from_config(
            {"checkpoint": d["student"], "runtime": "torch", "precision": "fp32"},
            twin.intr,
            heading,
        )
    _STUDENTS[key].set_heading(heading)
    cfg = DaggerConfig(d["student"], float(d["beta"]), int(d["hold_steps"]))
    return DaggerPilot(teacher, _STUDENTS[key], cfg, seed)


CARPET_SEEDS = 2**31 - 1
"""The range of a run's carpet seed, which with ``sim.randomize`` also seeds the run's whole scene
(floor, light, distractors, target): wide, so that runs do not share scenes (a range of 1000
gave 735 runs about 520 distinct scenes)."""


def run_carpet(rng: np.random.Generator) -> tuple[str, int]:
    """A run's own carpet (style, seed), drawn from the run's generator."""
    return str(rng.choice(CARPET_STYLES)), int(rng.integers(0, CARPET_SEEDS))


def generate_run(
    spec: dict, cfg: dict, runs_dir: str, jpeg_quality: int, material: dict | None = None
) -> dict:
    """Fly and record one run into ``runs_dir/<name>`` atomically; returns its statistics
    (``material``: :func:`config_material`, recorded in the run's meta for resuming)."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(spec["seed"])
    carpet = None
    # a new carpet seed per run; with sim.randomize (sim=twin_random) it seeds the run's scene
    if spec["randomize_carpet"] or (cfg["sim"] or {}).get("randomize"):
        carpet = run_carpet(rng)
    twin = _twin(cfg["sim"], cfg["camera"], spec["quality"], carpet, spec["distractors"])
    twin.set_gimbal(spec["gimbal_deg"])
    params = DroneParams(**cfg["drone"])
    final = Path(runs_dir) / spec["name"]
    with atomic_dir(final) as tmp:
        writer = RunWriter(tmp, spec["image_format"], jpeg_quality)
        if spec["kind"] == "teacher":
            info = _teacher_flight(spec, twin, cfg, writer)
        else:
            info = _perception_flight(spec, twin, params, rng, writer)
        writer.finish(
            {
                "name": spec["name"],
                "split": spec["split"],
                "kind": spec["kind"],
                "spec": spec,
                "spec_hash": spec_hash(spec),
                **(
                    {"config": material, "config_hash": config_key(material)}
                    if material is not None
                    else {}
                ),
                "intrinsics": twin.intr.to_dict(),
                "K": twin.intr.K,
                "gimbal_deg": spec["gimbal_deg"],
                "quality": spec["quality"],
                "seed": spec["seed"],
                "altitude": params.altitude,
                "carpet": list(carpet) if carpet else dict(cfg["sim"]["carpet"]),
                "source": "twin",
                "scene": twin.describe(),
                **info,
            },
            spec["table_format"],
        )
    return {"name": spec["name"], "frames": len(writer.rows), "seconds": time.perf_counter() - t0}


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
    g = cfg.generate  # (checked by nser.app.schema before the job starts)
    teacher = cfg.get("controller") is not None
    specs = teacher_specs(g, g.teacher) if teacher else run_specs(g, cfg.sim)
    if not specs:
        raise ConfigError(
            "generate.train_runs and generate.val_runs are both 0: nothing to generate."
        )
    # the user's files (target mesh, floor/wall images, calibration) before anything is written
    check_scene(to_container(cfg.sim), to_container(cfg.camera))
    _check_writable(out)
    runs_dir = out / "runs"
    runs_dir.mkdir(exist_ok=True)
    if stale := remove_stale_temporaries(runs_dir):
        log.info("removed %d unfinished run folder(s) of an interrupted job", stale)
    jobcfg = {
        k: to_container(cfg[k]) if cfg.get(k) is not None else None
        for k in ("sim", "camera", "drone", "controller", "perception", "flight")
    }
    material = config_material(jobcfg, teacher, int(g.jpeg_quality))
    todo, skipped = [], []
    for spec in specs:
        d = runs_dir / spec["name"]
        if d.exists():
            try:
                check_run(d, spec_hash(spec), material)  # a stale run is refused (StaleRunError)
            except DamagedRunError as exc:
                log.warning("regenerating a damaged run: %s", " ".join(str(exc).split()))
                todo.append(spec)
                continue
            skipped.append(spec["name"])
        else:
            todo.append(spec)
    stats: list[dict] = []
    t0 = time.perf_counter()
    total = len(todo)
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
                    generate_run(spec, jobcfg, str(runs_dir), int(g.jpeg_quality), material)
                )
                bar.advance(task)
        elif todo:

            def collect(_t: tuple, st: dict) -> None:
                stats.append(st)
                bar.advance(task)

            parallel(
                generate_run,
                [(s, jobcfg, str(runs_dir), int(g.jpeg_quality), material) for s in todo],
                workers,
                collect,
            )
    wall = time.perf_counter() - t0
    train = [runs_dir / s["name"] for s in specs if s["split"] == "train"]
    val = [runs_dir / s["name"] for s in specs if s["split"] == "val"]
    ds = write_dataset_yaml(out, train, val)
    # everything listed must be complete now
    metas = [check_run(runs_dir / s["name"], spec_hash(s), material) for s in specs]
    frames = sum(st["frames"] for st in stats)
    return {
        "runs": len(specs),
        "generated": len(todo),
        "skipped": len(skipped),
        "frames_generated": frames,
        "frames_total": sum(int(m["n_frames"]) for m in metas),
        "kind": "teacher" if teacher else "perception",
        "wall_s": round(wall, 2),
        "frames_per_s": round(frames / wall, 2) if wall > 0 and frames else None,
        "dataset_yaml": str(ds),
        "runs_dir": str(runs_dir),
    }


def main() -> Any:
    return cli("generate", run)


if __name__ == "__main__":
    main()
