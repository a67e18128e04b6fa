"""Perception measured against ground truth on any labelled frames (twin runs, imported videos,
another renderer's frames): detection rate, box IoU, mask IoU, and keypoint error in pixels.

The keypoints are the project's IBVS features: the corners of the oriented box of a car mask,
ordered front-first clockwise by its front/back parts (:mod:`nser.geometry.obb`). Two errors:

- ``corner_error_px``: the box corners of the predicted mask against those of the true mask,
  matched in the best cyclic order (the mask's geometry alone, front/back ignored);
- ``keypoint_error_px``: the ordered keypoints of the predicted part map (segmenter + splitter)
  against those of the true part map (twin part maps, or the true mask split at an annotated
  front point); a wrong front costs the full swap. With ``keypoint_order="heading"`` the
  predicted box is ordered as the flights' ``controller.keypoint_order=heading`` orders it,
  anchored at the true front's heading on the ground (frames whose run recorded the camera's
  pose): the keypoints the heading-ordered teacher flies on, given a right goal heading.

Each error is the mean distance of the 4 points, in the frame's pixels. Means count a missed car
as IoU 0; ``*_detected`` means are over the frames where the car was found.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from nser.core.errors import ConfigError, check_choice
from nser.data.ground_truth import Truth, View, mask_box
from nser.geometry.camera import pixel_scale
from nser.geometry.footprint import GroundView
from nser.geometry.heading import KEYPOINT_ORDERS, front_heading, heading_shift
from nser.geometry.iou import bbox_iou
from nser.geometry.obb import (
    PART_BACK,
    PART_FRONT,
    clockwise,
    keypoints_from_parts,
    oriented_box,
)
from nser.perception.yolo import mask_iou

MIN_GT_PIXELS = 60  # at 640 px width: a smaller true car is not a target (the teacher's gate)
KEYPOINT_THRESHOLD_PX = 10.0  # at 640 px width


@dataclass
class Prediction:
    """What a perception under test found in one frame."""

    mask: np.ndarray  # bool (H, W)
    confidence: float
    part: np.ndarray | None = None  # 0/1/2, where a splitter ran
    raw_mask: np.ndarray | None = None  # the segmenter's mask before refinement


Predictor = Callable[[np.ndarray], Prediction | None]


class SegmenterPredictor:
    """A segmenter (RGB → :class:`~nser.perception.yolo.Segmentation` or None), optionally
    followed by the mask splitter: the learned teacher's perception, frame by frame. Like the
    teacher, the splitter (and so the keypoints) runs only on masks of at least
    ``min_car_pixels`` (at 640 px width); the mask itself is scored whatever its size."""

    def __init__(
        self,
        segmenter: Callable,
        splitter: Any | None = None,
        min_car_pixels: float = 60,
        uses_view: bool = False,
    ) -> None:
        """``uses_view``: the segmenter weighs the car's size on the ground, so it is given
        each frame's camera (:meth:`~nser.data.ground_truth.View.ground`) where known."""
        self.segmenter, self.splitter, self.min_car_pixels = segmenter, splitter, min_car_pixels
        self.uses_view = uses_view

    takes_nose = True  # evaluate() gives each frame's NoseView (a splitter told the heading)

    def __call__(
        self, rgb: np.ndarray, view: GroundView | None = None, nose: Any = None
    ) -> Prediction | None:
        """``nose``: the frame's :class:`~nser.data.splitter_data.NoseView`, which a splitter
        told the heading needs; without one it does not run (no parts, as below its gate)."""
        seg = self.segmenter(rgb, view=view) if view is not None else self.segmenter(rgb)
        if seg is None or not np.asarray(seg.mask).any():
            return None
        mask = np.asarray(seg.mask) > 0
        gate = max(4, int(round(self.min_car_pixels * pixel_scale(rgb.shape[1]) ** 2)))
        part = None
        if self.splitter is not None and int(mask.sum()) >= gate:
            extra = ()
            if getattr(self.splitter, "told", False):
                direction = None if nose is None else nose.direction(mask)
                extra = None if direction is None else (direction,)
            if extra is not None:
                part = self.splitter.predict(rgb, mask, *extra)
        return Prediction(mask, float(seg.confidence), part, getattr(seg, "raw_mask", None))


def corner_error(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance of two boxes' corners (4, 2) in the best cyclic order (both clockwise)."""
    ca, cb = clockwise(a), clockwise(b)
    return float(min(np.linalg.norm(np.roll(ca, -k, axis=0) - cb, axis=1).mean() for k in range(4)))


def keypoint_error(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance of two ordered keypoint sets (4, 2)."""
    return float(np.linalg.norm(np.asarray(a, float) - np.asarray(b, float), axis=1).mean())


def part_ious(pred: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Front, back and their mean IoU of a predicted part map against the true one: the
    splitter's ``iou_parts``, here on the segmenter's mask instead of the true one."""
    f = mask_iou(pred == PART_FRONT, truth == PART_FRONT)
    b = mask_iou(pred == PART_BACK, truth == PART_BACK)
    return {"iou_front": f, "iou_back": b, "part_iou": (f + b) / 2}


def nearest_parts(mask: np.ndarray, parts: np.ndarray) -> np.ndarray:
    """The part map of ``mask`` where each of its pixels takes the part (front or back) of the
    nearest pixel of the true part map ``parts``: the best any split of a segmenter's mask can
    score against the truth, so :func:`part_ious` of it is what the mask alone costs."""
    mask = np.asarray(mask) > 0
    out = np.zeros(mask.shape, np.uint8)
    front, back = parts == PART_FRONT, parts == PART_BACK
    if not mask.any() or not (front.any() or back.any()):
        return out
    if not (front.any() and back.any()):
        out[mask] = PART_FRONT if front.any() else PART_BACK
        return out
    d_front = cv2.distanceTransform((~front).astype(np.uint8), cv2.DIST_L2, 3)
    d_back = cv2.distanceTransform((~back).astype(np.uint8), cv2.DIST_L2, 3)
    out[mask] = np.where(d_front[mask] <= d_back[mask], PART_FRONT, PART_BACK)
    return out


def jitter_mask(mask: np.ndarray, radius: int, grow: bool) -> np.ndarray:
    """``mask`` grown (``grow``) or shrunk by ``radius`` pixels (an elliptical structuring
    element): a segmenter's boundary error, made to order."""
    m = (np.asarray(mask) > 0).astype(np.uint8)
    if radius <= 0:
        return m > 0
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    return (cv2.dilate(m, k) if grow else cv2.erode(m, k)) > 0


def heading_keypoints(
    corners: np.ndarray, view: View, truth_kp: np.ndarray, frame_hw: tuple[int, int]
) -> np.ndarray | None:
    """Box ``corners`` (4, 2, clockwise) in the cyclic order whose front on the ground lies
    nearest the front of ``truth_kp`` (the true keypoints), as
    :class:`~nser.flight.controllers.TeacherController` orders them against the goal's
    heading; None where the frame's camera cannot cast them onto the ground."""
    intr = view.intr
    if intr.width != frame_hw[1]:
        intr = intr.scaled(frame_hw[1] / intr.width)
    heading = front_heading(intr.undistort(truth_kp), intr, view.yaw, view.pitch_down)
    if heading is None:
        return None
    k = heading_shift(intr.undistort(corners), intr, view.yaw, view.pitch_down, heading)
    return None if k is None else np.roll(np.asarray(corners, float), -k, axis=0)


def _box_iou(a: np.ndarray | None, b: np.ndarray | None) -> float:
    if a is None or b is None:
        return 0.0
    return bbox_iou(np.reshape(a, (2, 2)), np.reshape(b, (2, 2)))


@dataclass
class FrameResult:
    row: dict
    rgb: np.ndarray
    truth_mask: np.ndarray | None
    truth_kp: np.ndarray | None
    pred: Prediction | None
    pred_kp: np.ndarray | None


def evaluate_frame(
    truth: Truth,
    rgb: np.ndarray,
    pred: Prediction | None,
    min_gt_pixels: int,
    keypoint_order: str = "perception",
) -> FrameResult:
    """The per-frame metrics of one prediction against its ground truth; ``keypoint_order``
    as :data:`KEYPOINT_ORDERS` (see the module's docstring)."""
    shape = rgb.shape[:2]
    gt_mask = truth.mask(shape)
    gt_box = truth.box
    if gt_mask is not None and truth.has_car:
        gt_box = mask_box(gt_mask) if gt_mask.any() else None
    size = (
        float(gt_mask.sum())
        if gt_mask is not None
        else ((gt_box[2] - gt_box[0]) * (gt_box[3] - gt_box[1]) if gt_box is not None else 0.0)
    )
    car = gt_box is not None
    row: dict[str, Any] = {
        "frame": truth.label,
        "image": str(truth.image),
        "width": shape[1],
        "height": shape[0],
        "car": car,
        "ignored": bool(car and size < min_gt_pixels),
        "gt_pixels": int(size),
        "detected": pred is not None,
        "confidence": None if pred is None else pred.confidence,
        "box_iou": None,
        "mask_iou": None,
        "mask_iou_unrefined": None,
        "corner_error_px": None,
        "keypoint_error_px": None,
        "iou_front": None,
        "iou_back": None,
        "part_iou": None,
        "has_parts": False,
        "keypoint_anchored": None,
    }
    gt_kp = pred_kp = None
    if pred is not None and pred.part is not None:
        k = keypoints_from_parts(pred.part)
        pred_kp = None if k is None else k.points
    if car:
        row["box_iou"] = _box_iou(gt_box, mask_box(pred.mask) if pred is not None else None)
        if gt_mask is not None:
            row["mask_iou"] = mask_iou(pred.mask, gt_mask) if pred is not None else 0.0
            if pred is not None and pred.raw_mask is not None:
                row["mask_iou_unrefined"] = mask_iou(pred.raw_mask, gt_mask)
            elif pred is not None:
                row["mask_iou_unrefined"] = row["mask_iou"]
            else:
                row["mask_iou_unrefined"] = 0.0
            gt_corners = oriented_box(gt_mask)
            if pred is not None and gt_corners is not None:
                pc = oriented_box(pred.mask)
                if pc is not None:
                    row["corner_error_px"] = corner_error(pc, gt_corners)
            gt_part = truth.part(shape)
            if gt_part is not None and (gt_part > 0).any():
                k = keypoints_from_parts(gt_part)
                gt_kp = None if k is None else k.points
            if keypoint_order == "heading" and gt_kp is not None and pred is not None:
                pred_kp, row["keypoint_anchored"] = _heading_order(truth, pred, pred_kp, gt_kp)
            if gt_kp is not None and pred_kp is not None:
                row["keypoint_error_px"] = keypoint_error(pred_kp, gt_kp)
            row["has_parts"] = gt_part is not None and bool((gt_part > 0).any())
            if row["has_parts"] and pred is not None and pred.part is not None:
                row.update(part_ious(pred.part, gt_part))
        row["has_keypoints"] = gt_kp is not None
    else:
        row["has_keypoints"] = False
    return FrameResult(row, rgb, gt_mask, gt_kp, pred, pred_kp)


def _heading_order(
    truth: Truth, pred: Prediction, pred_kp: np.ndarray | None, gt_kp: np.ndarray
) -> tuple[np.ndarray | None, bool]:
    """The heading order's keypoints of a prediction, and whether the heading anchored them
    (else the splitter's order stands, or none without a splitter)."""
    if truth.view is None:
        return pred_kp, False
    corners = pred_kp
    if corners is None:
        box = oriented_box(pred.mask)
        if box is None:
            return None, False
        corners = clockwise(box)
    kp = heading_keypoints(corners, truth.view, gt_kp, pred.mask.shape)
    return (pred_kp, False) if kp is None else (kp, True)


def badness(row: dict) -> tuple:
    """Sort key, worst first: missed cars and false alarms, then the lowest IoU, then the
    largest keypoint error."""
    if row["car"] != row["detected"]:
        return (0, 0.0, 0.0)
    if not row["car"]:
        return (2, 1.0, 0.0)
    iou = row["mask_iou"] if row["mask_iou"] is not None else row["box_iou"]
    kp = row["keypoint_error_px"] or row["corner_error_px"] or 0.0
    return (1, float(iou), -float(kp))


def _mean(v: Iterable) -> float | None:
    v = [float(x) for x in v if x is not None]
    return float(np.mean(v)) if v else None


def summarise(rows: Sequence[dict], threshold_px: Callable[[int], float]) -> dict[str, Any]:
    """Means over the evaluated (not ignored) frames; misses count as IoU 0."""
    ev = [r for r in rows if not r["ignored"]]
    cars = [r for r in ev if r["car"]]
    neg = [r for r in ev if not r["car"]]
    det = [r for r in cars if r["detected"]]
    masked = [r for r in cars if r["mask_iou"] is not None]
    kp_rows = [r for r in cars if r["has_keypoints"]]
    within = [
        r["keypoint_error_px"] is not None and r["keypoint_error_px"] <= threshold_px(r["width"])
        for r in kp_rows
    ]
    kp = [r["keypoint_error_px"] for r in kp_rows if r["keypoint_error_px"] is not None]
    # per-part IoU where a splitter ran (some frame has parts): a frame with true parts but no
    # predicted ones (a miss, a mask under the splitter's gate) counts 0, like a missed mask
    parts = [r for r in cars if r.get("has_parts")]
    if not any(r["part_iou"] is not None for r in parts):
        parts = []

    def part(r: dict, key: str) -> float:
        return 0.0 if r[key] is None else float(r[key])

    return {
        "frames": len(ev),
        "car_frames": len(cars),
        "negative_frames": len(neg),
        "ignored_small": len(rows) - len(ev),
        "detection_rate": len(det) / len(cars) if cars else None,
        "false_positive_rate": sum(r["detected"] for r in neg) / len(neg) if neg else None,
        "box_iou": _mean(r["box_iou"] for r in cars),
        "box_iou_detected": _mean(r["box_iou"] for r in det),
        "mask_frames": len(masked),
        "mask_iou": _mean(r["mask_iou"] for r in masked),
        "mask_iou_detected": _mean(r["mask_iou"] for r in masked if r["detected"]),
        "mask_iou_unrefined": _mean(r["mask_iou_unrefined"] for r in masked),
        "corner_error_px": _mean(r["corner_error_px"] for r in det),
        "keypoint_frames": len(kp_rows),
        "keypoint_error_px": _mean(kp),
        "keypoint_error_px_median": float(np.median(kp)) if kp else None,
        "keypoint_error_px_p90": float(np.percentile(kp, 90)) if kp else None,
        "keypoint_within_rate": float(np.mean(within)) if within else None,
        "part_frames": len(parts),
        "part_iou": _mean(part(r, "part_iou") for r in parts),
        "part_iou_detected": _mean(r["part_iou"] for r in parts if r["part_iou"] is not None),
        "iou_front": _mean(part(r, "iou_front") for r in parts),
        "iou_back": _mean(part(r, "iou_back") for r in parts),
    }


@dataclass
class Evaluation:
    rows: list[dict]
    summary: dict[str, Any]
    worst: list[FrameResult] = field(default_factory=list)


def read_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise ConfigError(f"the labelled frame {path} cannot be read as an image.")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def evaluate(
    truths: Sequence[Truth],
    predictor: Predictor,
    *,
    min_gt_pixels: float = MIN_GT_PIXELS,
    keypoint_threshold_px: float = KEYPOINT_THRESHOLD_PX,
    scale_to_width: bool = True,
    worst: int = 12,
    keypoint_order: str = "perception",
    on_frame: Callable[[], None] | None = None,
) -> Evaluation:
    """Run ``predictor`` on every labelled frame and measure it (thresholds stated at 640 px
    width and scaled to each frame's width unless ``scale_to_width`` is False);
    ``keypoint_order``: the predicted keypoints' order (the module's docstring)."""
    check_choice("perceval.keypoint_order", keypoint_order, KEYPOINT_ORDERS)

    def scaled(v: float, width: int, power: int) -> float:
        return v * pixel_scale(width) ** power if scale_to_width else v

    rows: list[dict] = []
    kept: list[tuple[tuple, int, FrameResult]] = []
    for i, t in enumerate(truths):
        rgb = read_rgb(t.image)
        min_px = max(1, int(round(scaled(min_gt_pixels, rgb.shape[1], 2))))
        view = t.view.ground() if t.view is not None else None
        kw: dict[str, Any] = {}
        if view is not None and getattr(predictor, "uses_view", False):
            kw["view"] = view
        if t.view is not None and getattr(predictor, "takes_nose", False):
            kw["nose"] = t.view.nose()
        pred = predictor(rgb, **kw)
        res = evaluate_frame(t, rgb, pred, min_px, keypoint_order)
        rows.append(res.row)
        if worst > 0 and not res.row["ignored"]:
            kept.append((badness(res.row), i, res))
            kept.sort(key=lambda e: (e[0], e[1]))
            del kept[worst:]
        if on_frame is not None:
            on_frame()
    summary = summarise(rows, lambda w: scaled(keypoint_threshold_px, w, 1))
    summary["keypoint_threshold_px_at_640"] = keypoint_threshold_px
    summary["keypoint_order"] = keypoint_order
    if keypoint_order == "heading":
        summary["unanchored_frames"] = sum(r["keypoint_anchored"] is False for r in rows)
    return Evaluation(rows, summary, [e[2] for e in kept])


# ---- the picture sheet -----------------------------------------------------------------------

GT_BGR = (60, 220, 60)
PRED_BGR = (40, 40, 255)


def _draw_kp(img: np.ndarray, kp: np.ndarray | None, color: tuple, s: float, o: np.ndarray) -> None:
    if kp is None:
        return
    p = (np.asarray(kp) - o) * s
    cv2.polylines(img, [np.round(p).astype(np.int32)], True, color, 1, cv2.LINE_AA)
    for j, q in enumerate(p):
        c = tuple(int(round(v)) for v in q)
        cv2.circle(img, c, 4 if j < 2 else 2, color, -1 if j < 2 else 1, cv2.LINE_AA)


def _outline(
    img: np.ndarray, mask: np.ndarray | None, color: tuple, s: float, o: np.ndarray
) -> None:
    if mask is None or not mask.any():
        return
    cs, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cs = [np.round(((c.reshape(-1, 2) + 0.5) - o) * s).astype(np.int32) for c in cs]
    cv2.polylines(img, cs, True, color, 1, cv2.LINE_AA)


def _caption(row: dict) -> str:
    if not row["car"]:
        return f"{row['frame']}  no car, " + ("FALSE ALARM" if row["detected"] else "none found")
    if not row["detected"]:
        return f"{row['frame']}  MISSED ({row['gt_pixels']} px)"
    bits = [row["frame"]]
    if row["mask_iou"] is not None:
        bits.append(f"mask {row['mask_iou']:.2f}")
    bits.append(f"box {row['box_iou']:.2f}")
    if row["keypoint_error_px"] is not None:
        bits.append(f"kp {row['keypoint_error_px']:.1f}px")
    elif row["corner_error_px"] is not None:
        bits.append(f"corners {row['corner_error_px']:.1f}px")
    return "  ".join(bits)


def frame_tile(res: FrameResult, truth_box: np.ndarray | None, height: int = 200) -> np.ndarray:
    """One frame: the whole frame beside a zoom on the car, true outline and keypoints green,
    predicted red (front corners filled), with the frame's figures underneath."""
    rgb = res.rgb
    h, w = rgb.shape[:2]
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    s = height / h
    full = cv2.resize(bgr, (int(round(w * s)), height), interpolation=cv2.INTER_AREA)
    zero = np.zeros(2)
    pred_mask = None if res.pred is None else res.pred.mask
    _outline(full, res.truth_mask, GT_BGR, s, zero)
    _outline(full, pred_mask, PRED_BGR, s, zero)
    boxes = [
        b for b in (truth_box, None if pred_mask is None else mask_box(pred_mask)) if b is not None
    ]
    if truth_box is not None and res.truth_mask is None:
        cv2.rectangle(
            full,
            tuple(np.round(truth_box[:2] * s).astype(int)),
            tuple(np.round(truth_box[2:] * s).astype(int)),
            GT_BGR,
            1,
        )
    if boxes:  # zoom on the union of the true and predicted boxes
        b = np.array(
            [
                min(x[0] for x in boxes),
                min(x[1] for x in boxes),
                max(x[2] for x in boxes),
                max(x[3] for x in boxes),
            ]
        )
        c, half = (b[:2] + b[2:]) / 2, max(b[2] - b[0], b[3] - b[1]) * 0.65 + 4
        x0, y0 = int(max(0, c[0] - half)), int(max(0, c[1] - half))
        x1, y1 = int(min(w, c[0] + half)), int(min(h, c[1] + half))
        zs = height / max(1, max(x1 - x0, y1 - y0))
        zoom = cv2.resize(
            bgr[y0:y1, x0:x1],
            (max(1, int(round((x1 - x0) * zs))), max(1, int(round((y1 - y0) * zs)))),
            interpolation=cv2.INTER_NEAREST,
        )
        o = np.array([x0, y0], float)
        _outline(
            zoom, None if res.truth_mask is None else res.truth_mask[y0:y1, x0:x1], GT_BGR, zs, zero
        )
        _outline(zoom, None if pred_mask is None else pred_mask[y0:y1, x0:x1], PRED_BGR, zs, zero)
        if res.truth_mask is None and truth_box is not None:
            cv2.rectangle(
                zoom,
                tuple(np.round((truth_box[:2] - o) * zs).astype(int)),
                tuple(np.round((truth_box[2:] - o) * zs).astype(int)),
                GT_BGR,
                1,
            )
        _draw_kp(zoom, res.truth_kp, GT_BGR, zs, o)
        _draw_kp(zoom, res.pred_kp, PRED_BGR, zs, o)
        pad = np.zeros((height, height, 3), np.uint8)
        pad[: zoom.shape[0], : zoom.shape[1]] = zoom[:height, :height]
    else:
        pad = np.zeros((height, height, 3), np.uint8)
    tile = np.concatenate([full, np.full((height, 4, 3), 255, np.uint8), pad], axis=1)
    bar = np.full((22, tile.shape[1], 3), 255, np.uint8)
    cv2.putText(
        bar,
        _caption(res.row)[:80],
        (4, 16),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.45,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    return np.concatenate([tile, bar], axis=0)


def worst_sheet(
    results: Sequence[FrameResult], truths: dict[str, Truth], columns: int = 2, title: str = ""
) -> np.ndarray | None:
    """The worst frames as one BGR picture (None when there is none)."""
    if not results:
        return None
    tiles = [frame_tile(r, _truth_box(truths.get(r.row["image"]), r)) for r in results]
    th, tw = max(t.shape[0] for t in tiles), max(t.shape[1] for t in tiles)
    tiles = [
        cv2.copyMakeBorder(
            t, 0, th - t.shape[0], 0, tw - t.shape[1], cv2.BORDER_CONSTANT, value=(255, 255, 255)
        )
        for t in tiles
    ]
    rows_n = (len(tiles) + columns - 1) // columns
    head = 48
    sheet = np.full((rows_n * (th + 6) + head, columns * (tw + 6), 3), 255, np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, columns)
        y, x = head + r * (th + 6), c * (tw + 6)
        sheet[y : y + th, x : x + tw] = t
    lines = (
        (title or "worst frames")[:150],
        "green: truth, red: prediction (orange: both); filled dots: the front keypoints",
    )
    for j, text in enumerate(lines):
        cv2.putText(
            sheet, text, (6, 18 + 20 * j), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA
        )
    return sheet


def _truth_box(t: Truth | None, r: FrameResult) -> np.ndarray | None:
    if r.truth_mask is not None:
        return mask_box(r.truth_mask)
    return None if t is None else t.box
