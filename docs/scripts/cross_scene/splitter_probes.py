"""Probes of a mask splitter across cars, given the true car mask (docs/results.md).

    python docs/scripts/cross_scene/splitter_probes.py CKPT OUT.json NAME=RUN[,RUN...] ...

For each set of run folders (every frame with a part map, at most --max-frames), the per-part
IoU (mean of front and back) of:

- ``argmax``: the splitter's own decision (the larger logit inside the mask);
- ``line``: the least-squares line of (p_front - p_back) over the mask's pixel coordinates,
  front on its positive side (does a straight split of the same outputs do better?);
- ``perp``: a cut perpendicular to the mask's principal axis, at the position and orientation that
  agree best with the splitter's outputs;
- ``perp_bound``: that cut at the mask's centroid with the *true* orientation: what a straight
  perpendicular split could reach at best;
- ``bumper_pale`` / ``bumper_dark``: ``argmax`` after the orange pixels on and next to the car
  (hue 5-22, saturation and value > 120) are painted pale yellow / dark grey: does the held-out
  car's orange front bumper decide the splitter's answer?
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np

from nser.data.splitter_data import index_frames, load_frame, resolve_runs
from nser.geometry.obb import PART_BACK, PART_FRONT
from nser.perception.splitter import SplitterPredictor
from nser.perception.yolo import mask_iou


def part_iou(front: np.ndarray, parts: np.ndarray) -> float:
    car = parts > 0
    return (
        mask_iou(front & car, parts == PART_FRONT) + mask_iou(~front & car, parts == PART_BACK)
    ) / 2


def _soft(lg: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    return np.tanh(np.clip(lg[ys, xs, 0] - lg[ys, xs, 1], -8, 8) / 2)  # p_front - p_back


def line_split(lg: np.ndarray, m: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(m)
    x = np.stack([xs - xs.mean(), ys - ys.mean()], 1).astype(float)
    x = np.hstack([x / max(x.std(), 1e-6), np.ones((len(xs), 1))])
    w = np.linalg.lstsq(x, _soft(lg, ys, xs), rcond=None)[0]
    out = np.zeros_like(m)
    out[ys, xs] = x @ w > 0
    return out


def _axis(m: np.ndarray):
    ys, xs = np.nonzero(m)
    p = np.stack([xs, ys], 1).astype(float)
    d = p - p.mean(0)
    u = np.linalg.eigh(d.T @ d)[1][:, 1]
    return ys, xs, d @ u


def perp_split(lg: np.ndarray, m: np.ndarray) -> np.ndarray:
    ys, xs, s = _axis(m)
    t = _soft(lg, ys, xs)
    best = max(
        ((t * np.where(sg * (s - cut) > 0, 1, -1)).sum(), cut, sg)
        for cut in np.quantile(s, np.linspace(0.2, 0.8, 25))
        for sg in (1, -1)
    )
    out = np.zeros_like(m)
    out[ys, xs] = best[2] * (s - best[1]) > 0
    return out


def perp_bound(m: np.ndarray, parts: np.ndarray) -> float:
    ys, xs, s = _axis(m)
    out = np.zeros_like(m)
    out[ys, xs] = s > 0
    return max(part_iou(out, parts), part_iou(m & ~out, parts))


def repaint_orange(rgb: np.ndarray, m: np.ndarray, colour) -> np.ndarray:
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    orange = (hsv[..., 0] >= 5) & (hsv[..., 0] <= 22) & (hsv[..., 1] > 120) & (hsv[..., 2] > 120)
    near = cv2.dilate(m.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    out = rgb.copy()
    out[orange & near] = colour
    return out


def main(argv: list[str]) -> None:
    max_frames = 60
    if "--max-frames" in argv:
        i = argv.index("--max-frames")
        max_frames = int(argv[i + 1])
        argv = argv[:i] + argv[i + 2 :]
    ckpt, out_path, sets = argv[0], Path(argv[1]), argv[2:]
    sp = SplitterPredictor(ckpt)
    report: dict[str, dict] = {"checkpoint": ckpt, "roi_align": sp.roi_align}
    for spec in sets:
        name, runs = spec.split("=", 1)
        frames = [f for r in runs.split(",") for f in index_frames(resolve_runs(r, None))]
        scores: dict[str, list[float]] = {
            k: [] for k in ("argmax", "line", "perp", "perp_bound", "bumper_pale", "bumper_dark")
        }
        for f in frames[:max_frames]:
            rgb, mask, parts = load_frame(f)
            m = mask > 0
            lg = sp.logits(rgb, m)
            scores["argmax"].append(part_iou((lg[..., 0] >= lg[..., 1]) & m, parts))
            scores["line"].append(part_iou(line_split(lg, m), parts))
            scores["perp"].append(part_iou(perp_split(lg, m), parts))
            scores["perp_bound"].append(perp_bound(m, parts))
            for key, colour in (("bumper_pale", (255, 250, 225)), ("bumper_dark", (30, 30, 30))):
                lg2 = sp.logits(repaint_orange(rgb, m, colour), m)
                scores[key].append(part_iou((lg2[..., 0] >= lg2[..., 1]) & m, parts))
        report[name] = {"frames": len(scores["argmax"])}
        report[name].update({k: round(float(np.mean(v)), 3) for k, v in scores.items()})
        print(name, report[name], flush=True)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])
