"""Per-part IoU on YOLO's car masks, taken apart: what the mask costs, what the split costs.

For each frame with a visible car in the run folders given, the YOLO segmenter of the
``perception`` config (``perceval``'s composition, so its gate, refinement and size) finds the
car mask; then the parts are scored against the true part map (mean of front and back IoU; a frame
where YOLO finds nothing scores 0; ``not_the_car`` counts the detected frames whose instance has
IoU < 0.05 with the car) under four splits of the mask, over all frames and apart for frames
whose car is whole in view (``inside``) and frames whose car a frame edge cuts (``cut_by_edge``):

- ``told``:     the splitter checkpoint given (``model.context=told``), told the frame's nose;
- ``straight``: the straight line across the mask's centroid, square to the told nose (the split a
                told splitter's head starts from; no training);
- ``true_split``: each mask pixel takes the part of the nearest true part pixel (the best any
                splitter can do on this mask: the mask's own cost);
- and the same ``told`` and ``straight`` splits of the true mask, for reference.

A frame counts as detected at a gate when YOLO's most confident instance reaches it, so one pass at
the lowest gate gives every gate at or above it (the instance kept is the most confident either way).

python docs/scripts/cross_scene/yolo_parts.py YOLO.pt SPLITTER.ckpt OUT.json GATE[,GATE...] \
    NAME=RUN[,RUN...] ... [perception.KEY=VALUE ...]
"""

import json
import sys
from pathlib import Path

import cv2
import numpy as np

from nser.app.stages import resolved_config
from nser.core.io import atomic_write_text
from nser.data.ground_truth import read_run
from nser.data.splitter_data import nose_views
from nser.geometry.camera import Intrinsics
from nser.geometry.obb import PART_BACK, PART_FRONT
from nser.perception.evaluation import nearest_parts, part_ious
from nser.perception.learned import build_segmenter
from nser.perception.splitter import SplitterPredictor
from nser.perception.yolo import mask_iou


def parts_iou(pred: np.ndarray, truth: np.ndarray) -> float:
    """The mean of front and back IoU (nser.perception.evaluation.part_ious)."""
    return part_ious(pred, truth)["part_iou"]


def straight(mask: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """The mask split by the line across its centroid square to ``direction`` (du, dv)."""
    v, u = np.nonzero(mask)
    s = (u - u.mean()) * direction[0] + (v - v.mean()) * direction[1]
    out = np.zeros(mask.shape, np.uint8)
    out[v, u] = np.where(s > 0, PART_FRONT, PART_BACK)
    return out


def cut_by_edge(mask: np.ndarray) -> bool:
    """The car touches the frame's border: part of it lies outside the view."""
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())


def aggregate(rows: list[dict], gate: float) -> dict:
    """Detection and the mean scores of ``rows`` at ``gate`` (a miss scoring 0), and their
    means over the detected frames."""
    if not rows:
        return {}
    det = [r["confidence"] >= gate and "told" in r for r in rows]
    return {
        "detected": float(np.mean(det)),
        # the most confident instance is something else (a mat, a distractor)
        "not_the_car": int(sum(d and r["mask_iou"] < 0.05 for r, d in zip(rows, det, strict=True))),
        **{
            k: float(np.mean([r[k] if d else 0.0 for r, d in zip(rows, det, strict=True)]))
            for k in ("mask_iou", "told", "straight", "true_split")
        },
        **{
            f"{k}_on_detected": float(
                np.mean([r[k] for r, d in zip(rows, det, strict=True) if d] or [np.nan])
            )
            for k in ("mask_iou", "told", "straight", "true_split")
        },
    }


def car_frames(run: Path):
    """(frame row, true part map, RGB frame, its nose view) of each frame of ``run`` with the
    car in view (at least 60 true car pixels) and a known nose."""
    views = nose_views(run)
    for t in read_run(run):
        if t.part_path is None or t.name not in views:
            continue
        truth = cv2.imread(str(t.part_path), cv2.IMREAD_UNCHANGED)
        if truth is None or int((truth > 0).sum()) < 60:
            continue
        yield t, truth, cv2.cvtColor(cv2.imread(str(t.image)), cv2.COLOR_BGR2RGB), views[t.name]


def setup(yolo: str, ckpt: str, gate: float, args: list[str]):
    """The ``NAME=RUN[,RUN...]`` sets of ``args``, the perception config (``perceval``'s, with
    the YOLO, the lowest ``gate`` and the ``perception.KEY=VALUE`` overrides of ``args``) and
    the splitter."""
    sets = {
        a.split("=", 1)[0]: a.split("=", 1)[1].split(",")
        for a in args
        if "=" in a and not a.startswith("perception.")
    }
    extra = [a for a in args if a.startswith("perception.")]
    p = resolved_config(
        "perceval", [f"perception.yolo_weights={yolo}", f"perception.conf={gate}", *extra]
    )["perception"]
    return sets, p, SplitterPredictor(ckpt)


def segmented(yolo: str, p: dict, runs: list[str], segmenters: dict):
    """:func:`car_frames` of each run with YOLO's segmentation of the frame (None: no car),
    as ``(run, frame row, true part map, RGB frame, nose view, segmentation)``; ``segmenters``
    caches one segmenter a frame size."""
    for run in map(Path, runs):
        intr = Intrinsics.from_dict(json.loads((run / "meta.json").read_text())["intrinsics"])
        for t, truth, rgb, nose in car_frames(run):
            key = rgb.shape[:2]
            if key not in segmenters:
                segmenters[key] = build_segmenter(yolo, p, intr.scaled(rgb.shape[1] / intr.width))
            yield run, t, truth, rgb, nose, segmenters[key](rgb)


def main() -> None:
    yolo, ckpt, out_path, gates = sys.argv[1:5]
    gates = sorted(float(g) for g in gates.split(","))
    sets, p, sp = setup(yolo, ckpt, gates[0], sys.argv[5:])
    segmenters: dict = {}
    out: dict = {"config": {"perception": p, "splitter": ckpt, "gates": gates}}
    for name, runs in sets.items():
        rows = []
        for run, t, truth, rgb, nose, seg in segmented(yolo, p, runs, segmenters):
            car = truth > 0
            d_true = nose.direction(car)
            row = {
                "frame": f"{run.name}/{t.name}",
                "confidence": 0.0 if seg is None else float(seg.confidence),
                "told_truemask": parts_iou(sp.predict(rgb, car, d_true), truth),
                "straight_truemask": parts_iou(straight(car, d_true), truth),
                "cut": cut_by_edge(car),
            }
            mask = None if seg is None else np.asarray(seg.mask) > 0
            d = None if mask is None or mask.sum() < 4 else nose.direction(mask)
            if d is not None:
                row |= {
                    "mask_iou": mask_iou(mask, car),
                    "told": parts_iou(sp.predict(rgb, mask, d), truth),
                    "straight": parts_iou(straight(mask, d), truth),
                    "true_split": parts_iou(nearest_parts(mask, truth), truth),
                }
            rows.append(row)
        res = {"frames": len(rows)}
        for g in gates:
            res[f"gate_{g}"] = aggregate(rows, g) | {
                # the car whole in the frame, and the car a frame edge cuts
                where: {"frames": sum(r["cut"] == cut for r in rows)}
                | aggregate([r for r in rows if r["cut"] == cut], g)
                for where, cut in (("inside", False), ("cut_by_edge", True))
            }
        res |= {
            k: float(np.mean([r[k] for r in rows])) for k in ("told_truemask", "straight_truemask")
        }
        out[name] = res
        out[f"{name}_frames"] = rows
        print(name, json.dumps(res, indent=1))
    atomic_write_text(out_path, json.dumps(out, indent=1, default=str))


if __name__ == "__main__":
    main()
