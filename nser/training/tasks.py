"""The bodies of ``nser.train``'s experiments (one function per task)."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from nser.core.errors import ConfigError, DataError
from nser.core.io import atomic_write_text, read_json

log = logging.getLogger(__name__)


def dataset_yaml(root: str | Path) -> Path:
    p = Path(root) / "dataset.yaml"
    if not p.is_file():
        raise DataError(
            f"{p} does not exist: generate the twin data first, e.g. `python -m nser.generate` (writes data/twin/default) or `python -m nser.generate preset=quick` (data/twin/quick), and point data.root at it."
        )
    return p


def val_runs(root: str | Path) -> list[Path]:
    doc = yaml.safe_load(dataset_yaml(root).read_text())
    return [Path(p).parent for p in doc["val"]]


def held_out_frames(runs: list[Path], max_frames: int, min_pixels: int = 60, told: bool = False):
    """(rgb, gt part map, nose direction) of frames with a visible car from val runs, evenly
    subsampled. The direction (the car's nose on screen at the mask, for a splitter told the
    heading) is None unless ``told``; a told frame whose direction cannot be placed is left out."""
    from nser.data.splitter_data import nose_views

    items = []
    for run in runs:
        views = nose_views(run) if told else {}
        for img in sorted((run / "images").glob("*.*")):
            items.append((img, run / "parts" / f"{img.stem}.png", views.get(img.stem)))
    step = max(1, len(items) // max(1, max_frames))
    for img, part, view in items[::step][:max_frames]:
        p = cv2.imread(str(part), cv2.IMREAD_UNCHANGED)
        if p is None or int((p > 0).sum()) < min_pixels:
            continue
        direction = None if view is None else view.direction(p > 0)
        if told and direction is None:
            continue
        yield cv2.cvtColor(cv2.imread(str(img)), cv2.COLOR_BGR2RGB), p, direction


def held_out_truths(runs: list[Path], max_frames: int, min_pixels: int = 60) -> list:
    """Ground truth of val-run frames with a visible car, evenly subsampled (as
    :func:`held_out_frames`, for :func:`nser.perception.evaluation.evaluate`)."""
    from nser.data.ground_truth import read_run

    items = [t for run in runs for t in read_run(run)]
    step = max(1, len(items) // max(1, max_frames))
    keep = []
    for t in items[::step][:max_frames]:
        m = cv2.imread(str(t.mask_path), cv2.IMREAD_UNCHANGED) if t.mask_path else None
        if m is not None and int((m > 0).sum()) >= min_pixels:
            keep.append(t)
    return keep


def evaluate_segmenter(
    weights: str,
    root: str | Path,
    imgsz: int,
    conf: float,
    max_frames: int,
    refine: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Car-mask IoU of the YOLO wrapper on held-out twin frames (a miss counts as IoU 0), with
    its mask refinement (``refine``: radius, eps) and, beside it, of ultralytics' own masks;
    measured by the perception evaluation (:mod:`nser.perception.evaluation`)."""
    from nser.perception.evaluation import SegmenterPredictor, evaluate
    from nser.perception.yolo import YoloSegmenter, refine_kwargs

    seg = YoloSegmenter(weights, imgsz=imgsz, conf=conf, **refine_kwargs(refine))
    truths = held_out_truths(val_runs(root), max_frames)
    if not truths:
        raise DataError(
            f"no held-out frame with a visible car under {root}; generate val runs (generate.val_runs > 0)."
        )
    s = evaluate(truths, SegmenterPredictor(seg), scale_to_width=False, worst=0).summary
    return {
        "mask_iou": s["mask_iou"],
        "mask_iou_detected": s["mask_iou_detected"] or 0.0,
        "mask_iou_unrefined": s["mask_iou_unrefined"],
        "detection_rate": s["detection_rate"],
        "box_iou": s["box_iou"],
        "corner_error_px": s["corner_error_px"],
        "frames": s["car_frames"],
    }


def with_extra_runs(root: str | Path, extra: list[str], stride: int, out: Path) -> Path:
    """``root``'s dataset yaml plus every ``stride``-th frame of the train runs under each
    ``extra`` root (e.g. teacher flights: the views the learned teacher meets in flight), as a
    new yaml in ``out``; the val split stays ``root``'s."""
    if stride < 1:
        raise ConfigError(f"data.extra_stride={stride!r} must be an integer >= 1.")
    doc = yaml.safe_load(dataset_yaml(root).read_text())
    images: list[str] = []
    for r in extra:
        runs = sorted(Path(r, "runs").glob("*/meta.json"))
        if not runs:
            raise DataError(
                f"data.extra_runs: {r} holds no runs (<root>/runs/*/meta.json); give folders written by `python -m nser.generate`."
            )
        for meta in runs:
            if read_json(meta).get("split") != "train":
                continue
            frames = sorted((meta.parent / "images").glob("*.*"))
            images += [str(f.resolve()) for f in frames[::stride]]
    listing = out / "extra_train.txt"
    atomic_write_text(listing, "\n".join(images) + "\n")
    doc["train"] = list(doc["train"]) + [str(listing.resolve())]
    path = out / "dataset.yaml"
    atomic_write_text(path, yaml.safe_dump(doc, sort_keys=False))
    log.info("YOLO data: %s + %d frames of %s", root, len(images), ", ".join(map(str, extra)))
    return path


def train_yolo_task(c: dict, out: Path) -> dict[str, Any]:
    from nser.training.tracking import build_loggers, finish_loggers, log_metrics
    from nser.training.yolo import train_yolo

    y = c["yolo"]
    data = dataset_yaml(c["data"]["root"])
    extra = list(c["data"].get("extra_runs") or [])
    if extra:
        data = with_extra_runs(c["data"]["root"], extra, int(c["data"]["extra_stride"]), out)
    train_y = dict(y)
    if y.get("train_tile"):  # native-resolution tiles; the network still sees frames at imgsz
        from nser.data.yolo_tiles import write_yolo_tiles

        tile = int(y["train_tile"])
        data = write_yolo_tiles(
            data,
            out,
            tile,
            int(y.get("tiles_per_frame", 2)),
            int(y.get("seed", 0)),
            float(y.get("cut_tiles", 0.0)),
        )
        train_y["imgsz"] = tile
    loggers = build_loggers(c.get("logger"), out, str(c.get("experiment_name", "yolo")), c)
    status = "failed"
    try:
        res = train_yolo(data, out, train_y, loggers=loggers)
        ev = evaluate_segmenter(
            res["weights"],
            c["data"]["root"],
            int(y["imgsz"]),
            float(y["eval"]["conf"]),
            int(y["eval"]["max_frames"]),
            y["eval"].get("mask_refine"),
        )
        held = {f"held_out/{k}": v for k, v in ev.items()}
        log_metrics(loggers, held, step=int(y["epochs"]))
        status = "success"
    finally:
        finish_loggers(loggers, status)
    log.info(
        "YOLO held-out car-mask IoU %.3f (detection rate %.2f)",
        ev["mask_iou"],
        ev["detection_rate"],
    )
    return {**res, "imgsz": int(y["imgsz"]), "held_out": ev, "objective": ev["mask_iou"]}


def evaluate_splitter(
    checkpoint: str, root: str | Path, max_frames: int, mode: str | None = None
) -> dict[str, Any]:
    """Per-part IoU of the splitter on held-out twin frames, given the ground-truth car mask."""
    from nser.geometry.obb import PART_BACK, PART_FRONT
    from nser.perception.splitter import SplitterPredictor
    from nser.perception.yolo import mask_iou

    sp = SplitterPredictor(checkpoint, mode=mode)
    front, back = [], []
    for rgb, part, nose in held_out_frames(val_runs(root), max_frames, told=sp.told):
        pred = sp.predict(rgb, part > 0, nose)
        front.append(mask_iou(pred == PART_FRONT, part == PART_FRONT))
        back.append(mask_iou(pred == PART_BACK, part == PART_BACK))
    if not front:
        raise DataError(
            f"no held-out frame with a visible car under {root}; generate val runs (generate.val_runs > 0)."
        )
    return {
        "mode": sp.mode,
        "iou_front": float(np.mean(front)),
        "iou_back": float(np.mean(back)),
        "iou_parts": float((np.mean(front) + np.mean(back)) / 2),
        "frames": len(front),
    }


def train_splitter_task(c: dict, out: Path) -> dict[str, Any]:
    import lightning as L

    from nser.data.splitter_data import SplitterDataModule
    from nser.models.splitter import SplitterModule

    L.seed_everything(int(c.get("seed", 0)), workers=True)
    d, m = c["data"], c["model"]
    dataset_yaml(d["root"])  # a clear error when the data is missing
    dm = SplitterDataModule(
        train_sources=[d["root"], *d.get("extra_train", [])],
        val_sources=None,
        input_mode=m["input_mode"],
        roi_size=m["roi_size"],
        roi_margin=m["roi_margin"],
        full_size=m["full_size"],
        roi_align=m.get("roi_align", "box"),
        told=m.get("context", "none") == "told",
        batch_size=d["batch_size"],
        num_workers=d["num_workers"],
        augment=d["augment"],
    )
    res = _fit_and_evaluate(
        SplitterModule(**m),
        dm,
        c,
        out,
        lambda ckpt: evaluate_splitter(ckpt, d["root"], int(c["eval"]["max_frames"])),
        "iou_parts",
        "val/iou_parts",
    )
    if "held_out" in res:
        ev = res["held_out"]
        log.info("splitter held-out IoU front %.3f back %.3f", ev["iou_front"], ev["iou_back"])
    return res


def _fit_and_evaluate(
    module, dm, c: dict, out: Path, evaluate, objective: str, monitor: str
) -> dict[str, Any]:
    """Fit a LightningModule (the experiment's ``monitor``, else ``monitor``, maximised), then
    on rank 0 score its best checkpoint with ``evaluate`` into the same loggers
    (``held_out/*``); the result's ``objective`` is that score's ``objective`` key."""
    from nser.training.lightning_runner import fit
    from nser.training.tracking import finish_loggers, log_metrics

    res = fit(module, dm, c, out, monitor=str(c.get("monitor", monitor)), mode="max", finish=False)
    loggers = res.pop("loggers")
    if res["global_rank"] != 0:
        finish_loggers(loggers)
        return res
    if not res["best_checkpoint"]:  # trainer.fast_dev_run: Lightning saves no checkpoint
        finish_loggers(loggers)
        log.info("no checkpoint written (trainer.fast_dev_run?): held-out evaluation skipped")
        return res
    status = "failed"
    try:
        ev = evaluate(res["best_checkpoint"])
        log_metrics(loggers, {f"held_out/{k}": v for k, v in ev.items()}, step=res["epochs"])
        status = "success"
    finally:
        finish_loggers(loggers, status)
    log.info("held-out %s %.3f", objective, ev[objective])
    return {**res, "held_out": ev, "objective": ev[objective]}


def evaluate_refiner(checkpoint: str, root: str | Path, max_frames: int) -> dict[str, Any]:
    """Car-mask IoU, per frame at the frame's resolution, of the refiner on held-out twin frames
    against that of its input: each true mask degraded as in training, fixed by the frame."""
    from nser.data.refiner_data import RefinerDataset, degrade_mask
    from nser.data.splitter_data import load_frame
    from nser.perception.refine import NetRefiner
    from nser.perception.yolo import mask_iou

    ref = NetRefiner(checkpoint)
    ds = RefinerDataset(
        root, "val", ref.roi_size, ref.roi_margin, degrade=ref.module.hparams.degrade
    )
    step = max(1, len(ds) // max(int(max_frames), 1))
    refined, given = [], []
    for i in range(0, len(ds), step):
        rgb, mask, _ = load_frame(ds.frames[i])
        prob = np.clip(
            degrade_mask(mask, np.random.default_rng(i), ds.degrade, rgb), 1e-6, 1 - 1e-6
        )
        refined.append(mask_iou(ref(rgb, np.log(prob / (1 - prob))), mask))
        given.append(mask_iou(prob > 0.5, mask))
    if not refined:
        raise DataError(
            f"no held-out frame with a car mask under {root}; generate val runs (generate.val_runs > 0)."
        )
    return {
        "mask_iou": float(np.mean(refined)),
        "mask_iou_input": float(np.mean(given)),
        "frames": len(refined),
    }


def train_refiner_task(c: dict, out: Path) -> dict[str, Any]:
    import lightning as L

    from nser.data.refiner_data import RefinerDataModule
    from nser.models.refiner import RefinerModule

    L.seed_everything(int(c.get("seed", 0)), workers=True)
    d, m = c["data"], c["model"]
    dataset_yaml(d["root"])  # a clear error when the data is missing
    dm = RefinerDataModule(
        train_sources=[d["root"], *d.get("extra_train", [])],
        roi_size=m["roi_size"],
        roi_margin=m["roi_margin"],
        degrade=m.get("degrade"),
        batch_size=d["batch_size"],
        num_workers=d["num_workers"],
        augment=d["augment"],
    )
    return _fit_and_evaluate(
        RefinerModule(**m),
        dm,
        c,
        out,
        lambda ckpt: evaluate_refiner(ckpt, d["root"], int(c["eval"]["max_frames"])),
        "mask_iou",
        "val/iou",
    )


REAL_DATA_HINT = (
    "Record real flights with `python -m nser.fly backend=olympe fly.record=true` (a real Anafi or "
    "Sphinx, in the drone environment) and label them with `python -m nser.label "
    "label.source=data/real perception=learned hydra.run.dir=data/real/labels`; or use the twin's "
    "stand-in for the real domain (an appearance shift, not real data): `python -m nser.generate "
    "controller=teacher sim=twin_shifted generate.name=shifted`, then `python -m nser.label "
    "label.name=shifted label.source=data/twin/shifted_teacher`, and pass "
    "data.labels=[data/labels/shifted/labels.csv]."
)


def _check_labels(paths: list[str], real: bool) -> None:
    for p in paths:
        if not Path(p).is_file():
            hint = (
                REAL_DATA_HINT
                if real
                else (
                    "Create it with `python -m nser.generate controller=teacher` (teacher flights) and "
                    "`python -m nser.label` (teacher labels), or pass data.labels=[PATH]."
                )
            )
            raise DataError(f"the label table {p} does not exist. {hint}")


def _read_checkpoint(path: str | Path, key: str = "init_checkpoint") -> dict:
    """A torch checkpoint as a dict, or DataError (a folder, a damaged or foreign file) naming
    the config ``key`` it came from."""
    import torch

    p = Path(str(path))
    if p.is_dir():
        raise DataError(f"{key}={path} is a folder; give the checkpoint file (.ckpt).")
    try:
        state = torch.load(str(p), map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - unpickling raises many kinds
        raise DataError(
            f"{key} {path} cannot be read as a checkpoint ({type(exc).__name__}: {exc}); "
            "give the best checkpoint of `python -m nser.train experiment=student_pretrain_sim`."
        ) from exc
    if not isinstance(state, dict):
        raise DataError(f"{key} {path} is not a checkpoint of this project.")
    return state


def train_student_task(c: dict, out: Path) -> dict[str, Any]:
    import lightning as L

    from nser.data.student_data import StudentDataModule
    from nser.models.student import StudentModule
    from nser.training.lightning_runner import fit

    L.seed_everything(int(c.get("seed", 0)), workers=True)
    d, m = c["data"], c["model"]
    _check_labels(list(d["labels"]), bool(c.get("real_data_hint", False)))
    tables = [str(t) for t in d["labels"]]
    stride = int(d.get("frame_stride", 1))
    if stride > 1:  # every stride-th frame of each run (consecutive 15 Hz frames are near copies)
        import pandas as pd

        df = pd.concat([pd.read_csv(t) for t in tables], ignore_index=True)
        sub = df[df["frame"] % stride == 0] if "frame" in df else df.iloc[::stride]
        atomic_write_text(out / "labels_subsampled.csv", sub.to_csv(index=False))
        tables = [str(out / "labels_subsampled.csv")]
    kw = dict(
        label_tables=tables,
        val_fraction=float(d["val_fraction"]),
        batch_size=int(d["batch_size"]),
        num_workers=int(d["num_workers"]),
        copies=int(d["copies"]),
        seed=int(c.get("seed", 0)),
        image_size=int(d["image_size"]),
        val_label_tables=d.get("val_labels"),
        hflip=float(d.get("hflip", 0.0)),
        heading=bool(m.get("heading_input", False)),  # the model's input decides the data's
    )
    # resolve the bounds once (a preset, computed from the tables, or the init checkpoint's) so the
    # module and the data module record the same numbers
    init = c.get("init_checkpoint")
    if d["bounds"] == "checkpoint":
        if not init or not Path(str(init)).is_file():
            raise DataError(
                f"data.bounds=checkpoint needs an existing init_checkpoint (got {init!r})."
            )
        try:
            bounds = dict(_read_checkpoint(init)["hyper_parameters"]["bounds"])
        except (KeyError, TypeError) as exc:
            raise DataError(
                f"init_checkpoint {init} is not a student checkpoint of this project (no {exc})."
            ) from exc
    else:
        bounds = StudentDataModule(bounds=d["bounds"], **kw).bounds.to_dict()
    dm = StudentDataModule(bounds=bounds, **kw)
    module = StudentModule(
        arch=m["arch"],
        lr=float(m["lr"]),
        bounds=dm.bounds.to_dict(),
        weight_decay=float(m["weight_decay"]),
        image_size=int(d["image_size"]),
        lr_schedule=str(m.get("lr_schedule", "constant")),
        heading_input=bool(m.get("heading_input", False)),
    )
    if init:
        if not Path(str(init)).is_file():
            raise DataError(
                f"init_checkpoint={init} does not exist; it is the best checkpoint of `python -m nser.train experiment=student_pretrain_sim` (see its summary.json)."
            )
        state = _read_checkpoint(init)
        try:
            arch = state["hyper_parameters"]["arch"]
            if arch != m["arch"]:
                raise DataError(
                    f"init_checkpoint {init} holds a {arch} student but model.arch={m['arch']}; set model.arch={arch}."
                )
            told = bool(state["hyper_parameters"].get("heading_input", False))
            if told != module.heading_input:
                have, want = str(told).lower(), str(module.heading_input).lower()
                raise DataError(
                    f"init_checkpoint {init} holds a student with heading_input={have} but "
                    f"model.heading_input={want}; set model.heading_input={have}."
                )
            module.load_state_dict(state["state_dict"])
        except (KeyError, RuntimeError, TypeError) as exc:
            raise DataError(
                f"init_checkpoint {init} is not a student checkpoint of this project ({exc})."
            ) from exc
    res = fit(
        module,
        dm,
        c,
        out,
        monitor=str(c.get("monitor", "val/loss")),
        mode="min",
    )
    return {**res, "data": dm.describe(), "init_checkpoint": init}
