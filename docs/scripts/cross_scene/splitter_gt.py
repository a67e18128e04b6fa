"""The splitter's per-part IoU given the true car mask (as nser.train reports it), per set, and
the keypoints of its part map against the true part map's (nser.perception.evaluation's
keypoint error: the box of the true mask either way, so the error is the order, i.e. the front).

python docs/scripts/cross_scene/splitter_gt.py CKPT OUT.json NAME=RUN[,RUN...] ...
e.g. indomain=data/twin/quick_random17/runs/val_0000,data/twin/quick_random17/runs/val_0001
     heldout_val=data/twin/heldout_val/runs/val_0000,data/twin/heldout_val/runs/val_0001"""

import json
import sys
from pathlib import Path

import numpy as np

from nser.geometry.obb import PART_BACK, PART_FRONT, keypoints_from_parts
from nser.perception.evaluation import keypoint_error
from nser.perception.splitter import SplitterPredictor
from nser.perception.yolo import mask_iou
from nser.training.tasks import held_out_frames

sp = SplitterPredictor(sys.argv[1])
sets = {a.split("=", 1)[0]: a.split("=", 1)[1].split(",") for a in sys.argv[3:]}
out = {}
for name, runs in sets.items():
    f, b, kp = [], [], []
    for rgb, part, nose in held_out_frames([Path(r) for r in runs], 300, told=sp.told):
        pred = sp.predict(rgb, part > 0, nose)
        f.append(mask_iou(pred == PART_FRONT, part == PART_FRONT))
        b.append(mask_iou(pred == PART_BACK, part == PART_BACK))
        want, got = keypoints_from_parts(part), keypoints_from_parts(pred)
        if want is not None:
            kp.append(np.inf if got is None else keypoint_error(got.points, want.points))
    kp = np.asarray(kp)
    out[name] = {
        "frames": len(f),
        "iou_front": float(np.mean(f)),
        "iou_back": float(np.mean(b)),
        "iou_parts": float((np.mean(f) + np.mean(b)) / 2),
        "keypoints_median_px": float(np.median(kp)),
        "keypoints_within_10px": float(np.mean(kp <= 10.0)),
    }
    print(name, out[name], flush=True)
Path(sys.argv[2]).write_text(json.dumps(out, indent=1))
