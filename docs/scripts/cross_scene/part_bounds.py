"""What bounds per-part IoU on YOLO's masks: the best straight split, and the paper's labels.

For each frame with a visible car in the run folders given, YOLO (``perceval``'s composition, as
``yolo_parts.py`` runs it) finds the car mask, and its splits are scored against two part maps:

- the twin's: each pixel's surface point in front of or behind the plane across the car's
  heading through its footprint centre (``nser.render.geometry.part_map``);
- the paper's labels: the true mask split by the annotation rule (``nser.annotate``: a line
  across the mask's centroid, square to the direction of the car's front; here the told nose).

Splits of YOLO's mask (misses score 0):

- ``told``:       the told splitter checkpoint given;
- ``line``:       the best straight line square to the told nose (its offset chosen against the
                  twin's part map, 81 offsets): the most any straight split can score;
- ``true_split``: each pixel takes its nearest true part (the most any split can score);
- ``paper_straight`` / ``paper_told``: the straight split across YOLO's mask centroid, and the
                  told splitter, scored against the paper's labels.

And of the true mask: ``line_true`` (the best straight line), ``told_true`` (the told splitter).

python docs/scripts/cross_scene/part_bounds.py YOLO.pt SPLITTER.ckpt OUT.json NAME=RUN[,RUN...] ...
    [perception.KEY=VALUE ...]
"""

import json
import sys

import numpy as np
from yolo_parts import parts_iou, segmented, setup, straight

from nser.core.io import atomic_write_text
from nser.geometry.obb import PART_BACK, PART_FRONT
from nser.perception.evaluation import nearest_parts
from nser.perception.yolo import mask_iou

GATE = 0.5
OFFSETS = 81
KEYS = ("mask_iou", "told", "line", "true_split", "paper_straight", "paper_told")


def best_line(mask: np.ndarray, direction: np.ndarray, truth: np.ndarray) -> float:
    """The best per-part IoU against ``truth`` of a straight split of ``mask`` square to
    ``direction``, over ``OFFSETS`` offsets from one end of the mask to the other."""
    v, u = np.nonzero(mask)
    s = u * direction[0] + v * direction[1]
    best = 0.0
    for o in np.linspace(s.min(), s.max(), OFFSETS):
        out = np.zeros(mask.shape, np.uint8)
        out[v, u] = np.where(s > o, PART_FRONT, PART_BACK)
        best = max(best, parts_iou(out, truth))
    return best


def main() -> None:
    yolo, ckpt, out_path = sys.argv[1:4]
    sets, p, sp = setup(yolo, ckpt, GATE, sys.argv[4:])
    segmenters: dict = {}
    out: dict = {"config": {"perception": p, "splitter": ckpt, "gate": GATE}}
    for name, runs in sets.items():
        rows = []
        for run, t, truth, rgb, nose, seg in segmented(yolo, p, runs, segmenters):
            car = truth > 0
            d_true = nose.direction(car)
            paper = straight(car, d_true)
            row = {
                "frame": f"{run.name}/{t.name}",
                "line_true": best_line(car, d_true, truth),
                "told_true": parts_iou(sp.predict(rgb, car, d_true), truth),
            }
            mask = None if seg is None else np.asarray(seg.mask) > 0
            d = None if mask is None or mask.sum() < 4 else nose.direction(mask)
            if seg is not None and seg.confidence >= GATE and d is not None:
                told = sp.predict(rgb, mask, d)
                row |= {
                    "mask_iou": mask_iou(mask, car),
                    "told": parts_iou(told, truth),
                    "line": best_line(mask, d, truth),
                    "true_split": parts_iou(nearest_parts(mask, truth), truth),
                    "paper_straight": parts_iou(straight(mask, d), paper),
                    "paper_told": parts_iou(told, paper),
                }
            rows.append(row)
        res = {"frames": len(rows), "detected": float(np.mean(["told" in r for r in rows]))}
        res |= {k: float(np.mean([r.get(k, 0.0) for r in rows])) for k in KEYS}
        res |= {k: float(np.mean([r[k] for r in rows])) for k in ("line_true", "told_true")}
        out[name] = res
        out[f"{name}_frames"] = rows
        print(name, json.dumps(res, indent=1))
    atomic_write_text(out_path, json.dumps(out, indent=1, default=str))


if __name__ == "__main__":
    main()
