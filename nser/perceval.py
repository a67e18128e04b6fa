"""``python -m nser.perceval``: perception measured on any labelled frames.

The frames are a run folder (twin, recorded or imported by ``nser.ingest``), a dataset root with
``runs/``, or a folder of images; the ground truth is the run's own (masks/, parts/, labels/,
boxes.csv) or ``perceval.labels`` (YOLO-seg or YOLO box txt files, COCO JSON, plain boxes; see
:mod:`nser.data.ground_truth`). The perception under test is the learned teacher's front end:
the YOLO weights given (``perception.yolo_weights``) and, when a splitter checkpoint is given,
the mask splitter, whose part map orders the keypoints (``perceval.keypoint_order=heading``: the
heading on the ground orders them, as the heading-ordered teacher flies). Writes ``per_frame.csv``,
``worst_frames.png`` and the means in ``summary.json``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
from omegaconf import DictConfig

from nser.app.job import cli, to_container
from nser.core.errors import ConfigError
from nser.core.io import atomic_write_bytes, atomic_write_text
from nser.data.ground_truth import read_truth
from nser.perception.evaluation import (
    KEYPOINT_THRESHOLD_PX,
    MIN_GT_PIXELS,
    SegmenterPredictor,
    evaluate,
    worst_sheet,
)

log = logging.getLogger(__name__)

# the per-frame figures summary.json repeats (per_frame.csv has every column)
PER_FRAME_KEYS = (
    "frame",
    "car",
    "ignored",
    "detected",
    "confidence",
    "box_iou",
    "mask_iou",
    "corner_error_px",
    "keypoint_error_px",
    "part_iou",
)


def build_predictor(p: dict) -> Callable[[np.ndarray], Any]:
    """The perception under test from the ``perception`` group (learned only), as the flights
    build it: ``runtime``, ``precision`` and the tracking ``window`` included. The CPU runtimes
    compile for one input size, so a predictor is built for each frame size met."""
    if p.get("name") != "learned":
        raise ConfigError(
            f"perception={p.get('name')!r} is not applicable: the oracle reads the ground truth it "
            "would be scored against. Evaluate perception=learned with "
            "perception.yolo_weights=best.pt (and optionally perception.splitter_checkpoint=X.ckpt)."
        )
    from nser.perception.learned import _checkpoint

    yolo = _checkpoint(p.get("yolo_weights"), "yolo_weights", "yolo_sim")
    split = None
    if p.get("splitter_checkpoint"):
        split = _checkpoint(p["splitter_checkpoint"], "splitter_checkpoint", "splitter_sim")
    return _PerFrameSize(p, yolo, split)


class _PerFrameSize:
    """A :class:`SegmenterPredictor` for each frame size where the perception depends on it
    (a CPU runtime's fixed input, the tracking window's side); one for all sizes otherwise."""

    def __init__(self, p: dict, yolo: str, splitter: str | None) -> None:
        self.p, self.yolo, self.splitter = p, yolo, splitter
        self.by_size = str(p.get("runtime", "torch")) != "torch" or bool(
            (p.get("window") or {}).get("enabled", False)
        )
        self._built: dict[tuple[int, int] | None, SegmenterPredictor] = {}
        self.uses_view = (p.get("footprint") or {}).get("area_m2") is not None

    def _build(self, hw: tuple[int, int]) -> SegmenterPredictor:
        from types import SimpleNamespace

        from nser.perception.learned import build_segmenter, build_splitter

        seg = build_segmenter(self.yolo, self.p, SimpleNamespace(height=hw[0], width=hw[1]))
        splitter = build_splitter(self.splitter, self.p, hw) if self.splitter else None
        sized = (self.p.get("footprint") or {}).get("area_m2") is not None
        return SegmenterPredictor(
            seg, splitter, float(self.p.get("min_car_pixels", 60)), uses_view=sized
        )

    takes_nose = True

    def __call__(self, rgb: np.ndarray, view: Any = None, nose: Any = None) -> Any:
        hw = (int(rgb.shape[0]), int(rgb.shape[1]))
        key = hw if self.by_size else None
        if key not in self._built:
            self._built[key] = self._build(hw)
        return self._built[key](rgb, view=view, nose=nose)


def subsample(items: list, max_frames: int | None) -> list:
    """At most ``max_frames`` items, evenly spread (all when None)."""
    if max_frames is None:
        return items
    if not (isinstance(max_frames, int) and max_frames >= 1):
        raise ConfigError(
            f"perceval.max_frames={max_frames!r} must be null (all) or an integer >= 1."
        )
    return items[:: max(1, len(items) // max_frames)][:max_frames]


def run_evaluation(c: dict, out: Path, predictor=None) -> dict[str, Any]:
    """The job's body: ``c["perceval"]`` (``source`` at least; the rest as in conf/perceval.yaml)
    and ``c["perception"]``; ``predictor`` replaces the configured perception (tests, other
    callers such as the pipeline's held-out stage). Writes per_frame.csv and worst_frames.png
    into ``out``; returns the summary."""
    e = c["perceval"]
    if not e.get("source"):
        raise ConfigError(
            "perceval.source is not set: give a run folder, a dataset root (runs/) or a folder of "
            "images with perceval.labels=PATH."
        )
    truths = read_truth(
        e["source"],
        e.get("labels"),
        str(e.get("format", "auto")),
        e.get("coco_category"),
        e.get("front_points"),
    )
    truths = subsample(truths, e.get("max_frames"))
    Path(out).mkdir(parents=True, exist_ok=True)
    if predictor is None:
        predictor = build_predictor(c["perception"])
    from rich.progress import Progress

    with Progress(disable=not e.get("progress", True)) as bar:
        task = bar.add_task(f"perceval {len(truths)} frames", total=len(truths))
        ev = evaluate(
            truths,
            predictor,
            min_gt_pixels=float(e.get("min_gt_pixels", MIN_GT_PIXELS)),
            keypoint_threshold_px=float(e.get("keypoint_threshold_px", KEYPOINT_THRESHOLD_PX)),
            worst=int(e.get("worst", 12)),
            keypoint_order=str(e.get("keypoint_order", "perception")),
            on_frame=lambda: bar.advance(task),
        )
    table = out / "per_frame.csv"
    atomic_write_text(table, pd.DataFrame(ev.rows).to_csv(index=False, float_format="%.4f"))
    s = ev.summary
    sheet = worst_sheet(
        ev.worst,
        {str(t.image): t for t in truths},
        title=f"{e['source']}: {s['frames']} frames, detection {_pct(s['detection_rate'])}, "
        f"mask IoU {_num(s['mask_iou'])}, keypoints {_num(s['keypoint_error_px'])} px",
    )
    sheet_path = None
    if sheet is not None:
        sheet_path = atomic_write_bytes(
            out / "worst_frames.png", cv2.imencode(".png", sheet)[1].tobytes()
        )
    log.info(
        "perception on %d frames: detection %s, box IoU %s, mask IoU %s, keypoint error %s px, "
        "part IoU %s",
        s["frames"],
        _pct(s["detection_rate"]),
        _num(s["box_iou"]),
        _num(s["mask_iou"]),
        _num(s["keypoint_error_px"]),
        _num(s["part_iou"]),
    )
    return {
        "source": str(e["source"]),
        "labels": e.get("labels"),
        **s,
        "per_frame_csv": str(table),
        "worst_frames_png": str(sheet_path) if sheet_path else None,
        "objective": s["mask_iou"] if s["mask_iou"] is not None else s["box_iou"],
        "per_frame": [{k: r[k] for k in PER_FRAME_KEYS} for r in ev.rows],
    }


def _pct(v: float | None) -> str:
    return "–" if v is None else f"{100 * v:.1f} %"


def _num(v: float | None) -> str:
    return "–" if v is None else f"{v:.3f}"


def run(cfg: DictConfig, out: Path) -> dict:
    return run_evaluation(to_container(cfg), out)


def main() -> Any:
    return cli("perceval", run)


if __name__ == "__main__":
    main()
