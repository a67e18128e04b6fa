"""``python -m nser.label``: teacher-labelling of recorded frames (twin or real).

Runs NSER-IBVS (``perception=oracle`` on twin runs with part maps, ``perception=learned`` on any
RGB frames) over every frame of the source runs, in order, and writes the student's label table:
``labels.csv`` (image, run, frame, cmd_roll, cmd_pitch, cmd_yaw, error_px); frames without a
target are skipped. It also writes the command-bounds table of what it labelled (paper Table 1):
``bounds.json`` and ``bounds.md``. Each run's labels are written atomically to
``runs/<run>.csv`` (then ``runs/<run>.json``, the source run's identity), so an interrupted job
resumes: only into a folder labelled with the same configuration (``resume.json``, see
:mod:`nser.core.resume`); a source run changed since is labelled again, a damaged one refused.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
from omegaconf import DictConfig

from nser.app.job import cli, to_container
from nser.core.errors import ConfigError, DataError
from nser.core.io import atomic_write_text, read_json, write_json
from nser.core.resume import (
    check_folder,
    config_key,
    file_sha1,
    identify_files,
    without_unkeyed,
)
from nser.data.runs import YAW_COLUMNS, check_run, read_table
from nser.data.student_data import CMD_COLUMNS as AXES
from nser.data.student_data import HEADING_COLUMNS
from nser.flight.controllers import TeacherController, build_perception, goal_heading
from nser.flight.goal import capture_goal_view, load_goal, load_goal_heading
from nser.flight.session import configured_heading, flight_heading
from nser.geometry.camera import Intrinsics
from nser.perception.base import Observation

log = logging.getLogger(__name__)


def find_runs(sources: list[str]) -> list[Path]:
    """Run folders named directly, or all runs under dataset roots (``<root>/runs/*``)."""
    runs: list[Path] = []
    for s in sources:
        p = Path(s)
        if (p / "meta.json").is_file():
            runs.append(p)
        elif (p / "runs").is_dir():
            runs.extend(
                sorted(
                    d for d in (p / "runs").iterdir() if d.is_dir() and not d.name.startswith(".")
                )
            )
        else:
            raise DataError(
                f"label.source {p} is neither a run folder (with meta.json) nor a dataset root (with runs/); record or generate data there first."
            )
    if not runs:
        raise DataError(f"label.source {sources} holds no runs.")
    return runs


def bounds_table(df: pd.DataFrame) -> dict[str, dict[str, int]]:
    """Min/max of each labelled command (paper Table 1: vx = roll, vy = pitch, wz = yaw)."""
    return (
        {ax: {"min": int(df[ax].min()), "max": int(df[ax].max())} for ax in AXES} if len(df) else {}
    )


def bounds_markdown(b: dict, title: str = "Labelled") -> str:
    head = "| | vx min | vx max | vy min | vy max | wz min | wz max |\n| --- | --- | --- | --- | --- | --- | --- |\n"
    if not b:
        return head + f"| {title} | – | – | – | – | – | – |\n"
    vals = " | ".join(f"{b[a]['min']} | {b[a]['max']}" for a in AXES)
    return head + f"| {title} | {vals} |\n"


def run_scene_of(meta: Mapping[str, Any] | None) -> tuple | None:
    """A randomised twin run's scene as :mod:`nser.generate` recorded it: ((carpet style, seed),
    distractors, quality); ``None`` for a run of a fixed scene or not from the twin."""
    meta = meta or {}
    carpet = meta.get("carpet")
    if meta.get("source") != "twin" or not (meta.get("scene") or {}).get("draw"):
        return None
    if not (isinstance(carpet, list) and len(carpet) == 2):
        return None
    spec = meta.get("spec") or {}
    return (
        (str(carpet[0]), int(carpet[1])),
        int(spec.get("distractors", 0)),
        str(meta.get("quality", "low")),
    )


class _Goals:
    """Goal features per (resolution, gimbal, scene): from goal.file, or captured in the twin;
    with the car's heading there (rad, the twin's yaw frame) for
    ``controller.keypoint_order=heading``. A run of a randomised scene (``sim=twin_random``: a
    new car and room each run) is labelled against the goal captured in its own scene, rebuilt
    from its meta, as its teacher flight was flown: one goal file is one scene's."""

    def __init__(self, c: dict, perception_cfg: dict) -> None:
        self.c, self.pcfg, self.cache = c, perception_cfg, {}
        self._warned = False

    def get(self, intr: Intrinsics, gimbal: float, meta: Mapping | None = None) -> np.ndarray:
        return self.view(intr, gimbal, meta)[0]

    def view(
        self, intr: Intrinsics, gimbal: float, meta: Mapping | None = None
    ) -> tuple[np.ndarray, float | None]:
        scene = run_scene_of(meta)
        key = (intr.width, intr.height, gimbal, scene)
        if key in self.cache:
            return self.cache[key]
        f = self.c.get("goal", {}).get("file")
        if scene is not None:
            self._check_sim(meta)
            if f and not self._warned:
                log.info(
                    "goal.file=%s is not used for runs of randomised scenes: each is labelled "
                    "against the goal captured in its own scene",
                    f,
                )
                self._warned = True
            self.cache[key] = self._capture(intr, gimbal, scene)
        elif f:
            self.cache[key] = (load_goal(Path(f), intr), load_goal_heading(Path(f)))
        else:
            self.cache[key] = self._capture(intr, gimbal, None)
        return self.cache[key]

    def _check_sim(self, meta: Mapping) -> None:
        """A randomised run's scene is rebuilt from this job's ``sim``: it must be the run's."""
        recorded = (meta.get("config") or {}).get("sim")
        mine = identify_files(without_unkeyed({"sim": self.c["sim"]}))["sim"]
        if recorded is not None and config_key(recorded) != config_key(mine):
            raise ConfigError(
                f"run {meta.get('name')} was generated with sim={recorded.get('name')!r} in "
                f"another configuration than this job's sim={self.c['sim'].get('name')!r}; its "
                "randomised scene (and so its goal) is rebuilt from the sim config, so label it "
                f"with the sim it was generated with (sim={recorded.get('name')} and the same "
                "sim.* overrides)."
            )

    def _capture(
        self, intr: Intrinsics, gimbal: float, scene: tuple | None
    ) -> tuple[np.ndarray, float | None]:
        from nser.flight.backends import TwinBackend
        from nser.sim.twin import Twin, run_scene

        cam = dict(self.c["camera"], width=intr.width, height=intr.height)
        twin = None
        if scene is not None:
            carpet, distractors, quality = scene
            twin = Twin(run_scene(self.c["sim"], carpet, distractors), cam, quality=quality)
        be = TwinBackend(self.c["sim"], cam, self.c["drone"], twin=twin)
        try:
            v = capture_goal_view(be, build_perception(self.pcfg, be.intr), gimbal)
        finally:
            be.close()
        return v.points, goal_heading(v.points, intr, v.yaw, gimbal)

    def heading(
        self, intr: Intrinsics, gimbal: float, real: bool, meta: Mapping | None = None
    ) -> float | None:
        """The car's heading in the yaw frame of a run, by the flights' rule
        (:func:`~nser.flight.session.flight_heading`): ``goal.heading_deg`` where given, turned
        by 180° when the goal names the car's tail its front; else the goal's own, on twin runs
        only (a real run's yaw is the compass's)."""
        front = self.view(intr, gimbal, meta)[1]
        return flight_heading(front, configured_heading(self.c.get("goal") or {}), self.c, real)


def label_material(c: dict) -> dict:
    """What a label folder's tables depend on: the teacher (controller, perception, flight), the
    goal (its file by content, or the twin it is captured in), camera, drone and the source."""
    src = c["label"]["source"]
    sources = [src] if isinstance(src, str) else list(src)
    return identify_files(
        {
            **without_unkeyed(
                {g: c.get(g) for g in ("controller", "perception", "flight", "goal")}
            ),
            **{g: c.get(g) for g in ("sim", "camera", "drone")},
            "source": [str(Path(s).resolve()) for s in sources],
        }
    )


def run_identity(run: Path, meta: dict) -> dict:
    """What identifies a source run's content: its folder, its meta (by content) and frames."""
    return {
        "path": str(run.resolve()),
        "meta_sha1": file_sha1(run / "meta.json"),
        "n_frames": int(meta["n_frames"]),
    }


def label_run(run: Path, c: dict, goals: _Goals, meta: dict | None = None) -> pd.DataFrame:
    meta = meta if meta is not None else check_run(run)
    it = meta.get("intrinsics")
    if not it:
        raise DataError(
            f"{run}/meta.json has no intrinsics; the run format needs them (width, height, f, cx, cy)."
        )
    intr = Intrinsics.from_dict(it)  # with the calibrated lens a run was rendered with, if any
    gimbal = float(meta.get("gimbal_deg", c["flight"]["gimbal_deg"]))
    perception = build_perception(c["perception"], intr)
    if c["perception"]["name"] == "oracle" and not (run / "parts").is_dir():
        raise DataError(
            f"{run} has no parts/ (ground truth), so perception=oracle cannot label it; use perception=learned."
        )
    real = str(meta.get("kind", "")).startswith("real")
    heading = goals.heading(intr, gimbal, real, meta)
    ctrl = TeacherController(
        perception,
        intr,
        goals.get(intr, gimbal, meta),
        c["controller"],
        float(meta.get("altitude", c["drone"]["altitude"])),
        gimbal,
        heading if c["controller"].get("keypoint_order") == "heading" else None,
    )
    ctrl.reset()
    table = read_table(run)
    ext = meta.get("image_format", "jpg")
    yaw_col = next((k for k in YAW_COLUMNS if k in table.columns), None)
    yaws = table[yaw_col].to_numpy(float) if yaw_col else np.full(len(table), np.nan)
    # a splitter told the heading splits by the car's nose: the twin's, where the run has it
    noses = table["car_yaw"].to_numpy(float) if "car_yaw" in table.columns else None
    if noses is None and getattr(perception, "told", False):
        perception.set_heading(heading)
    rows = []
    for j, (i, yaw) in enumerate(zip(table["frame"].astype(int), yaws, strict=True)):
        img = run / "images" / f"{i:06d}.{ext}"
        part = None
        if c["perception"]["name"] == "oracle":
            part = cv2.imread(str(run / "parts" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        rgb = (
            None
            if not perception.needs_rgb
            else cv2.cvtColor(cv2.imread(str(img)), cv2.COLOR_BGR2RGB)
        )
        extra = {} if noses is None else {"car_heading": float(noses[j])}
        d = ctrl(Observation(float(i), rgb, part, pose={"yaw": float(yaw)}, extra=extra))
        if not d.valid:
            continue
        rows.append(
            {
                "image": str(img.resolve()),
                "run": meta.get("name", run.name),
                "frame": int(i),
                "cmd_roll": int(d.pcmd[0]),
                "cmd_pitch": int(d.pcmd[1]),
                "cmd_yaw": int(d.pcmd[2]),
                "error_px": round(float(d.error_norm), 3),
                # what a heading-told student (model.heading_input) is given besides the frame
                "yaw": float(yaw),
                "car_heading": np.nan if heading is None else float(heading),
            }
        )
    return pd.DataFrame(
        rows, columns=["image", "run", "frame", *AXES, "error_px", *HEADING_COLUMNS]
    )


def run(cfg: DictConfig, out: Path) -> dict:
    c = to_container(cfg)
    src = c["label"]["source"]
    if not src:
        raise ConfigError(
            "label.source is not set: give a dataset root or run folder(s) (label.source=DIR or label.source=[A,B])."
        )
    runs = find_runs([src] if isinstance(src, str) else list(src))
    metas = [check_run(r) for r in runs]  # content first: a damaged source run is refused
    per_run = out / "runs"
    check_folder(
        out,
        "label",
        label_material(c),
        has_results=(out / "labels.csv").is_file() or any(per_run.glob("*.csv")),
        hint="Write to another folder (label.name=NEW or hydra.run.dir=DIR) or delete this one.",
    )
    goals = _Goals(c, c["perception"])
    per_run.mkdir(parents=True, exist_ok=True)
    tables, skipped = [], 0
    from rich.progress import Progress

    with Progress(disable=not c["label"]["progress"]) as bar:
        task = bar.add_task(f"label {len(runs)} runs ({c['perception']['name']})", total=len(runs))
        for r, meta in zip(runs, metas, strict=True):
            f, done = per_run / f"{r.name}.csv", per_run / f"{r.name}.json"
            ident = run_identity(r, meta)
            old = read_json(done) if done.is_file() and f.is_file() else None
            if old is not None and old.get("source") == ident:
                df = pd.read_csv(f)
                skipped += 1
            else:
                if old is not None:
                    log.warning(
                        "source run %s changed since it was labelled: labelling it again", r
                    )
                df = label_run(r, c, goals, meta)
                atomic_write_text(f, df.to_csv(index=False))
                write_json(done, {"source": ident})  # last: marks the run's labels done
            tables.append(df)
            bar.advance(task)
    labels = pd.concat(tables, ignore_index=True) if tables else pd.DataFrame()
    atomic_write_text(out / "labels.csv", labels.to_csv(index=False))
    frames = sum(int(m["n_frames"]) for m in metas)
    b = bounds_table(labels)
    write_json(out / "bounds.json", {"bounds": b, "frames_labelled": len(labels)})
    atomic_write_text(
        out / "bounds.md",
        "Command bounds of the labelled frames (paper Table 1 layout):\n\n" + bounds_markdown(b),
    )
    if len(labels) == 0:
        raise DataError(
            f"no frame of {len(runs)} runs had a target, so nothing was labelled; check the perception and the frames."
        )
    return {
        "runs": len(runs),
        "runs_resumed": skipped,
        "frames": frames,
        "labelled": len(labels),
        "skipped_no_target": frames - len(labels),
        "labels_csv": str(out / "labels.csv"),
        "bounds": b,
        "mean_error_px": float(labels["error_px"].mean()) if len(labels) else math.nan,
    }


def main() -> Any:
    return cli("label", run)


if __name__ == "__main__":
    main()
