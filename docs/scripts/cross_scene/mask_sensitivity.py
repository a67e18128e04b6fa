"""How a splitter's per-part IoU moves when its input mask is off by a pixel or two, as a
segmenter's is: the true car mask grown or shrunk by r pixels (nser.data.splitter_data.jitter_mask),
split, and scored against the true part map; beside it the best split of that mask
(nearest_parts: each pixel the nearest true part).

python docs/scripts/cross_scene/mask_sensitivity.py CKPT OUT.json RADII NAME=RUN[,RUN...] ...
e.g. ... 1,2 heldout_val=data/twin/heldout_val/runs/val_0000,data/twin/heldout_val/runs/val_0001"""

import json
import sys
from pathlib import Path

import cv2
import numpy as np

from nser.core.io import atomic_write_text
from nser.data.splitter_data import nose_views
from nser.perception.evaluation import jitter_mask, nearest_parts, part_ious
from nser.perception.splitter import SplitterPredictor
from nser.perception.yolo import mask_iou


def parts_iou(pred: np.ndarray, truth: np.ndarray) -> float:
    """The mean of front and back IoU (nser.perception.evaluation.part_ious)."""
    return part_ious(pred, truth)["part_iou"]


def frames(runs: list[Path], told: bool):
    """(rgb, true part map, NoseView or None) of the runs' frames with a visible car."""
    for run in runs:
        views = nose_views(run) if told else {}
        for img in sorted((run / "images").glob("*.*")):
            part = cv2.imread(str(run / "parts" / f"{img.stem}.png"), cv2.IMREAD_UNCHANGED)
            if part is None or int((part > 0).sum()) < 60 or (told and img.stem not in views):
                continue
            yield cv2.cvtColor(cv2.imread(str(img)), cv2.COLOR_BGR2RGB), part, views.get(img.stem)


sp = SplitterPredictor(sys.argv[1])
radii = [int(r) for r in sys.argv[3].split(",")]
sets = {a.split("=", 1)[0]: a.split("=", 1)[1].split(",") for a in sys.argv[4:]}
variants = [("true", 0, True)]
variants += [(f"{g}{r}", r, g == "grown") for r in radii for g in ("grown", "shrunk")]
out: dict = {"checkpoint": sys.argv[1]}
for name, runs in sets.items():
    rows: dict[str, list] = {v[0]: [] for v in variants}
    for rgb, part, view in frames([Path(r) for r in runs], sp.told):
        car = part > 0
        for label, r, grow in variants:
            m = jitter_mask(car, r, grow)
            direction = () if view is None else (view.direction(m),)
            if not m.any() or (direction and direction[0] is None):
                rows[label].append((0.0, 0.0, 0.0))
                continue
            pred = sp.predict(rgb, m, *direction)
            best = nearest_parts(m, part)
            rows[label].append((mask_iou(m, car), parts_iou(pred, part), parts_iou(best, part)))
    out[name] = {
        label: dict(
            frames=len(v),
            mask_iou=float(np.mean([x[0] for x in v])),
            split_iou_parts=float(np.mean([x[1] for x in v])),
            best_split_iou_parts=float(np.mean([x[2] for x in v])),
        )
        for label, v in rows.items()
    }
    print(name, json.dumps(out[name], indent=1))
atomic_write_text(sys.argv[2], json.dumps(out, indent=1))
