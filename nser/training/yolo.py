"""YOLO11n-seg training through ultralytics on the twin's YOLO-seg export (offline).

Every epoch reaches the Lightning loggers of the ``logger`` group (:mod:`nser.training.tracking`),
and ultralytics' own integrations stay off; an interrupted run resumes from its ``last.pt``.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from nser.core.errors import DataError
from nser.perception.yolo import build_yolo
from nser.training.tracking import YoloTracking, disable_ultralytics_integrations

log = logging.getLogger(__name__)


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
    if not Path(dataset_yaml).is_file():
        raise DataError(
            f"dataset yaml {dataset_yaml} does not exist; produce it with `python -m nser.generate` (it writes <run dir>/dataset.yaml)."
        )
    model = build_yolo(y.get("weights"))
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
        model = build_yolo(str(resume))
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
