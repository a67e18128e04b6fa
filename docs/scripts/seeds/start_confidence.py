"""YOLO's top confidence on the first frame of each flight of an evaluation (its start pose).

Renders the twin at each flight's first row (x, y, z, yaw of ``flights/*.csv``, the camera and
sim of the evaluation's ``resolved_config.yaml``) and prints, per start pose, the lowest and the
median top confidence and how many starts fall below the teacher's 0.75 gate.

    python docs/scripts/seeds/start_confidence.py <evaluate folder> <yolo best.pt> [imgsz]
"""

from __future__ import annotations

import glob
import sys

import numpy as np
import pandas as pd
from omegaconf import OmegaConf
from ultralytics import YOLO

from nser.sim.twin import Twin


def main(folder: str, weights: str, imgsz: int = 640, gate: float = 0.75) -> None:
    cfg = OmegaConf.to_container(OmegaConf.load(f"{folder}/resolved_config.yaml"), resolve=True)
    sim, cam = cfg["sim"], cfg["camera"]
    twin = Twin(sim, cam, quality=sim.get("quality", "low"))
    twin.set_gimbal(float(cfg["flight"].get("gimbal_deg", 45)))
    yolo = YOLO(weights)
    by_pose: dict[str, list[float]] = {}
    try:
        for f in sorted(glob.glob(f"{folder}/flights/*.csv")):
            row = pd.read_csv(f, nrows=1).iloc[0]
            frame = twin.render(row.x, row.y, row.z, row.yaw, rgb=True)
            r = yolo.predict(frame.rgb[..., ::-1].copy(), imgsz=imgsz, conf=0.01, verbose=False)[0]
            conf = float(r.boxes.conf.max()) if len(r.boxes) else 0.0
            by_pose.setdefault(f.split("/")[-1].rsplit("_", 1)[0], []).append(conf)
    finally:
        twin.close()
    for pose, cs in by_pose.items():
        low = sum(c < gate for c in cs)
        print(
            f"{pose:12s} min {min(cs):.3f} median {np.median(cs):.3f} below {gate}: {low}/{len(cs)}"
        )


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], *(int(a) for a in sys.argv[3:4]))
