"""YOLO11n-seg through ultralytics: offline training on the twin's YOLO-seg export, and the
inference wrapper the teacher uses (confidence gate 0.75, best instance, full-resolution mask).

Models are built from ``yolo11n-seg.yaml`` (no pretrained weights exist offline) or from a
``.pt`` file the user gives; a ``.pt`` name that is not on disk is refused before ultralytics can
try to download it.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from nser._offline import disable_ultralytics_sync, ensure_offline
from nser.core.errors import DataError

log = logging.getLogger(__name__)

CONF_GATE = 0.75  # a detection counts only at confidence ≥ 0.75 (DESIGN §4)
ARCH_YAML = "yolo11n-seg.yaml"


def _yolo(weights: str | None):
    import torch

    ensure_offline()
    threads = torch.get_num_threads()
    import ultralytics.utils.torch_utils as torch_utils
    from ultralytics import YOLO

    # ultralytics' select_device() sets torch's threads to cores − 1 at every predict/train setup
    # (1 on a 2-core machine, which then also slows the splitter and student after it): keep the
    # process's own thread count (all cores, or a worker's share)
    torch_utils.NUM_THREADS = threads

    disable_ultralytics_sync()
    if not weights or str(weights).endswith((".yaml", ".yml")):
        return YOLO(weights or ARCH_YAML, task="segment")
    p = Path(weights)
    if not p.is_file():
        raise DataError(
            f"YOLO weights {p} do not exist (nothing is downloaded). Train them with "
            "`python -m nser.train experiment=yolo_sim`, or give the path of a .pt you have."
        )
    return YOLO(str(p), task="segment")


def _no_amp_download(device: str) -> None:
    """ultralytics' AMP check downloads a model on CUDA; decide AMP without it."""
    import ultralytics.engine.trainer as trainer

    trainer.check_amp = lambda model: str(device) not in ("cpu", "mps")


def train_yolo(
    dataset_yaml: Path, out_dir: Path, y: Mapping[str, Any], loggers: Sequence[Any] = ()
) -> dict[str, Any]:
    """Train YOLO11n-seg on an ultralytics dataset yaml; returns metrics and the weights path.

    ``loggers`` (Lightning loggers from the ``logger`` group) receive every epoch's losses,
    validation metrics and learning rates, so YOLO runs show up in the same tracker as the
    Lightning experiments; ultralytics' own integrations stay off."""
    from nser.training.tracking import YoloTracking, disable_ultralytics_integrations

    if not Path(dataset_yaml).is_file():
        raise DataError(
            f"dataset yaml {dataset_yaml} does not exist; produce it with `python -m nser.generate` (it writes <run dir>/dataset.yaml)."
        )
    model = _yolo(y.get("weights"))
    disable_ultralytics_integrations()
    tracking = YoloTracking(loggers)
    device = str(y.get("device", "cpu"))
    _no_amp_download(device)
    args = dict(
        data=str(dataset_yaml),
        imgsz=int(y["imgsz"]),
        epochs=int(y["epochs"]),
        batch=int(y["batch"]),
        device=device,
        workers=int(y.get("workers", 2)),
        project=str(out_dir),
        name="yolo",
        exist_ok=True,
        plots=bool(y.get("plots", False)),
        single_cls=True,
        seed=int(y.get("seed", 0)),
        deterministic=False,
        # start from the given .pt's weights; from scratch for the architecture yaml
        pretrained=bool(y.get("weights")) and not str(y.get("weights")).endswith((".yaml", ".yml")),
        verbose=False,
        patience=int(y.get("patience", 50)),
        mosaic=float(y.get("mosaic", 1.0)),
        close_mosaic=int(y.get("close_mosaic", 2)),
        amp=bool(y.get("amp", True)),
        cache=y.get("cache", False),
        val=True,
        lr0=float(y.get("lr0", 0.01)),
        warmup_epochs=float(y.get("warmup_epochs", 1.0)),
        # nominal batch: ultralytics accumulates gradients up to it (64), which on a few hundred
        # frames leaves a handful of optimiser steps an epoch; nbs = batch steps every batch
        nbs=int(y.get("nbs", 64)),
    )
    resume = Path(out_dir) / "yolo" / "weights" / "last.pt"
    if bool(y.get("resume", True)) and resume.is_file():
        log.info("resuming YOLO training from %s", resume)
        model = _yolo(str(resume))
        tracking.attach(model)
        try:
            model.train(resume=True)
        except AssertionError:  # the run had already finished: nothing to resume
            pass
    else:
        tracking.attach(model)
        model.train(**args)
    tracking.replay_results(Path(out_dir) / "yolo" / "results.csv")  # multi-GPU: no callbacks
    best = Path(out_dir) / "yolo" / "weights" / "best.pt"
    trainer = getattr(model, "trainer", None)
    metrics = {
        k.replace("metrics/", ""): float(v)
        for k, v in (getattr(trainer, "metrics", None) or {}).items()
        if "metrics/" in k
    }
    return {"weights": str(best if best.is_file() else resume), "yolo_metrics": metrics}


@dataclass
class Segmentation:
    mask: np.ndarray  # (H, W) bool at the frame's resolution
    confidence: float
    polygon: np.ndarray  # (N, 2) pixel coordinates


class YoloSegmenter:
    """Car segmentation of RGB frames: best instance above the confidence gate, or None."""

    def __init__(
        self, weights: str, imgsz: int = 640, conf: float = CONF_GATE, device: str = "cpu"
    ) -> None:
        self.model = _yolo(weights)
        self.imgsz, self.conf, self.device = int(imgsz), float(conf), device
        names = getattr(self.model, "names", None) or {}
        if self.model.task != "segment":
            raise DataError(
                f"YOLO weights {weights} are a {self.model.task} model, not a segmentation model; train one with `python -m nser.train experiment=yolo_sim`."
            )
        self.names = names

    def __call__(self, rgb: np.ndarray) -> Segmentation | None:
        bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)  # ultralytics treats arrays as BGR
        r = self.model.predict(
            bgr,
            imgsz=self.imgsz,
            conf=self.conf,
            retina_masks=True,
            verbose=False,
            device=self.device,
        )[0]
        if r.masks is None or r.boxes is None or len(r.boxes) == 0:
            return None
        i = int(r.boxes.conf.argmax())
        m = r.masks.data[i].cpu().numpy() > 0.5
        if m.shape != rgb.shape[:2]:  # retina masks are at the input size; guard anyway
            m = (
                cv2.resize(
                    m.astype(np.uint8),
                    (rgb.shape[1], rgb.shape[0]),
                    interpolation=cv2.INTER_NEAREST,
                )
                > 0
            )
        poly = r.masks.xy[i] if r.masks.xy else np.zeros((0, 2))
        return Segmentation(m, float(r.boxes.conf[i]), np.asarray(poly))


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0
