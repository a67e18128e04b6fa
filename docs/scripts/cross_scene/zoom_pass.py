"""Does a second, magnified YOLO pass sharpen the car mask of an unseen car?

YOLO-seg draws its masks from prototypes at a quarter of its input size: at 640 the car of the
goal view (≈ 45×56 px) is ≈ 11×14 prototype cells, so a resolution limit on the mask's IoU is
plausible. Here each frame's full-frame mask (the perception config of ``perceval``, as
``yolo_parts.py``) is followed by a second pass on a square crop around its box, resized up to
the second pass's input (``SIZE`` px): the crop is the box's long side plus ``MARGIN`` of it on
each side, or ``MIN_SIDE`` px when larger. The crop's mask is pasted back and scored like the
first (car-mask IoU, told-splitter per-part IoU, the best split of the mask), frame by frame.

python docs/scripts/cross_scene/zoom_pass.py YOLO.pt SPLITTER.ckpt OUT.json NAME=RUN[,RUN...] ...
"""

import json
import math
import sys
from pathlib import Path

import numpy as np
from yolo_parts import car_frames, parts_iou

from nser.core.io import atomic_write_text
from nser.perception.evaluation import nearest_parts
from nser.perception.splitter import SplitterPredictor
from nser.perception.window import Window, mask_box
from nser.perception.yolo import YoloSegmenter, letterbox_hw, mask_iou, refine_kwargs

GATE = 0.5
PASSES = {  # name: (second pass input SIZE, MARGIN, MIN_SIDE)
    "z320_m25": (320, 0.25, 0),
    "z320_m50": (320, 0.5, 0),
    "z320_s120": (320, 0.25, 120),
    "z320_s160": (320, 0.25, 160),
    "z640_m50": (640, 0.5, 0),
}


def crop_around(box, hw, margin: float, min_side: int) -> Window:
    x0, y0, x1, y1 = box
    s = min(max(min_side, math.ceil(max(x1 - x0, y1 - y0) * (1 + 2 * margin))), min(hw))
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    wx = int(min(max(round(cx - s / 2), 0), hw[1] - s))
    wy = int(min(max(round(cy - s / 2), 0), hw[0] - s))
    return Window(wx, wy, s)


def score(sp, rgb, mask: np.ndarray | None, truth: np.ndarray, nose) -> dict | None:
    """Car-mask IoU, the told split's and the best split's per-part IoU of ``mask``."""
    d = None if mask is None or mask.sum() < 4 else nose.direction(mask)
    if d is None:
        return None
    return {
        "mask_iou": mask_iou(mask, truth > 0),
        "told": parts_iou(sp.predict(rgb, mask, d), truth),
        "true_split": parts_iou(nearest_parts(mask, truth), truth),
    }


def main() -> None:
    yolo, ckpt, out_path = sys.argv[1:4]
    sets = {a.split("=", 1)[0]: a.split("=", 1)[1].split(",") for a in sys.argv[4:]}
    sp = SplitterPredictor(ckpt)
    kw = {"conf": GATE, **refine_kwargs(None)}
    nets: dict = {}
    out: dict = {"config": {"yolo": yolo, "splitter": ckpt, "gate": GATE, "passes": PASSES}}
    for name, runs in sets.items():
        rows = []
        for run in map(Path, runs):
            for t, truth, rgb, nose in car_frames(run):
                hw = rgb.shape[:2]
                if "search" not in nets:
                    nets["search"] = YoloSegmenter(
                        yolo, imgsz=640, input_hw=letterbox_hw(hw, 640), **kw
                    )
                row: dict = {"frame": f"{run.name}/{t.name}"}

                seg = nets["search"](rgb)
                first = None if seg is None else np.asarray(seg.mask) > 0
                row["search"] = score(sp, rgb, first, truth, nose)
                box = None if first is None else mask_box(first)
                for tag, (size, margin, min_side) in PASSES.items():
                    if box is None:
                        row[tag] = None
                        continue
                    win = crop_around(box, hw, margin, min_side)
                    if tag not in nets:
                        nets[tag] = YoloSegmenter(yolo, imgsz=size, input_hw=(size, size), **kw)
                    near = (box[0] - win.x0, box[1] - win.y0, box[2] - win.x0, box[3] - win.y0)
                    z = nets[tag](win.crop(rgb), near=near)
                    if z is None:  # the magnified pass finds nothing: keep the first mask
                        row[tag] = score(sp, rgb, first, truth, nose)
                        continue
                    full = np.zeros(hw, bool)
                    full[win.y0 : win.y0 + win.side, win.x0 : win.x0 + win.side] = z.mask
                    row[tag] = score(sp, rgb, full, truth, nose)
                rows.append(row)
        res = {}
        for tag in ("search", *PASSES):
            vals = [r[tag] for r in rows]
            res[tag] = {
                k: float(np.mean([v[k] if v else 0.0 for v in vals]))
                for k in ("mask_iou", "told", "true_split")
            } | {"detected": int(sum(v is not None for v in vals))}
        out[name], out[f"{name}_frames"] = res, rows
        print(name, len(rows), json.dumps(res, indent=1), flush=True)
    atomic_write_text(out_path, json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
