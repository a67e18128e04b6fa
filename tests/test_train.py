"""``python -m nser.train``: YOLO (ultralytics) and splitter (Lightning) experiments end to end on
tiny twin data, offline; clear errors for missing data and checkpoints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import run_job


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny") / "ds"
    res = run_job(
        "generate",
        "preset=quick",
        "camera.width=160",
        "camera.height=90",
        "generate.train_runs=2",
        "generate.val_runs=1",
        "generate.frames_per_run=8",
        "generate.gimbals=[45]",
        "generate.progress=false",
        f"hydra.run.dir={out}",
    )
    assert res.returncode == 0, res.stderr[-2000:]
    return out


@pytest.mark.slow
def test_yolo_tiles_hold_the_car_at_native_scale(tiny_data, tmp_path):
    import cv2

    from nser.core.errors import DataError
    from nser.data.yolo_tiles import tile_origin, write_yolo_tiles

    mask = np.zeros((90, 160), bool)
    mask[40:60, 100:130] = True
    rng = np.random.default_rng(0)
    for _ in range(50):  # the first tile of a frame always holds the car's whole box
        x, y = tile_origin(mask, 64, rng, around_car=True)
        assert 0 <= x <= 96 and 0 <= y <= 26 and x <= 100 and x + 64 >= 130 and y <= 40
        assert y + 64 >= 60
    yaml_path = write_yolo_tiles(tiny_data / "dataset.yaml", tmp_path, tile=64, per_frame=2)
    root = yaml_path.parent
    train = sorted((root / "train" / "images").glob("*.jpg"))
    assert len(train) == 2 * 2 * 8 and len(list((root / "val" / "images").glob("*.jpg"))) == 8
    img = cv2.imread(str(train[0]))
    assert img.shape == (64, 64, 3)  # a crop at the frame's scale, not a resize
    labels = [(root / "train" / "labels" / f"{f.stem}.txt").read_text() for f in train]
    first = [t for f, t in zip(train, labels, strict=True) if f.stem.endswith("_0")]
    assert sum(bool(t) for t in first) >= len(first) - 2  # the car is in nearly every frame
    for t in filter(None, labels):
        xy = np.array(t.split()[1:], float)
        assert t.startswith("0 ") and xy.min() >= 0.0 and xy.max() <= 1.0
    mtime = yaml_path.stat().st_mtime
    assert write_yolo_tiles(tiny_data / "dataset.yaml", tmp_path, 64, 2) == yaml_path
    assert yaml_path.stat().st_mtime == mtime  # complete copy reused
    with pytest.raises(DataError, match="larger than the frames"):
        write_yolo_tiles(tiny_data / "dataset.yaml", tmp_path, tile=96, per_frame=1)
    with pytest.raises(DataError, match="multiple of 32"):
        write_yolo_tiles(tiny_data / "dataset.yaml", tmp_path, tile=50)


def test_cut_tiles_cut_the_car_at_a_tile_side(tmp_path):
    """``yolo.cut_tiles``: a tile across the car keeps part of its box, cut at one tile side,
    as a frame's edge cuts the car in flight; where no side can cut it, the whole box."""
    from nser.core.errors import DataError
    from nser.data.yolo_tiles import CUT_KEEP, tile_origin, write_yolo_tiles

    mask = np.zeros((360, 640), bool)
    mask[200:230, 280:340] = True
    rng = np.random.default_rng(0)
    for _ in range(200):
        x, y = tile_origin(mask, 160, rng, around_car=True, cut=True)
        assert 0 <= x <= 480 and 0 <= y <= 200
        kept = mask[y : y + 160, x : x + 160].sum() / mask.sum()
        assert CUT_KEEP[0] - 0.05 < kept < CUT_KEEP[1] + 0.05, kept
    tiny = np.zeros((360, 640), bool)
    tiny[200:201, 300:301] = True  # a one-pixel car cannot be cut: the tile holds it
    x, y = tile_origin(tiny, 160, rng, around_car=True, cut=True)
    assert tiny[y : y + 160, x : x + 160].sum() == 1
    with pytest.raises(DataError, match="yolo.cut_tiles"):
        write_yolo_tiles(tmp_path / "dataset.yaml", tmp_path, 64, 1, cut_share=1.5)


def test_yolo_experiment_trains_offline_and_reports_mask_iou(tiny_data, tmp_path):
    out = tmp_path / "yolo"
    res = run_job(
        "train",
        "experiment=yolo_sim",
        f"data.root={tiny_data}",
        "yolo.epochs=1",
        "yolo.imgsz=160",  # whole frames at native scale, trained on tiles of it
        "yolo.train_tile=64",
        "yolo.tiles_per_frame=1",
        "yolo.batch=4",
        "yolo.workers=0",
        f"hydra.run.dir={out}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert (out / "yolo" / "weights" / "last.pt").is_file()
    assert s["imgsz"] == 160 and (out / "tiles64x1-s0" / "dataset.yaml").is_file()
    assert {"mask_iou", "mask_iou_unrefined", "detection_rate", "frames"} <= set(
        s["held_out"]
    ) and s["held_out"]["frames"] > 0
    assert "mAP50(M)" in s["yolo_metrics"]


def test_splitter_experiment_trains_and_evaluates(tiny_data, tmp_path):
    out = tmp_path / "sp"
    args = [
        "experiment=splitter_sim",
        f"data.root={tiny_data}",
        "trainer.max_epochs=2",
        "model.roi_size=32",
        "data.batch_size=4",
        "data.num_workers=0",
        "trainer.enable_progress_bar=false",
        f"hydra.run.dir={out}",
    ]
    res = run_job("train", *args)
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["best_checkpoint"].endswith(".ckpt") and s["epochs"] >= 1
    h = s["held_out"]
    assert 0.0 <= h["iou_front"] <= 1.0 and h["mode"] == "roi" and h["frames"] > 0
    assert (out / "csv" / "metrics.csv").is_file()  # the csv logger
    # resume: the same run folder continues from last.ckpt to more epochs
    res = run_job(
        "train",
        *args[:-2],
        "trainer.max_epochs=3",
        "trainer.enable_progress_bar=false",
        f"hydra.run.dir={out}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads((out / "summary.json").read_text())["epochs"] == 3


def test_refiner_experiment_trains_and_evaluates(tiny_data, tmp_path):
    out = tmp_path / "ref"
    res = run_job(
        "train",
        "experiment=refiner_sim",
        f"data.root={tiny_data}",
        "trainer.max_epochs=1",
        "model.roi_size=32",
        "data.batch_size=4",
        "data.num_workers=0",
        "trainer.enable_progress_bar=false",
        f"hydra.run.dir={out}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    h = s["held_out"]
    assert s["best_checkpoint"].endswith(".ckpt") and h["frames"] > 0
    assert 0.0 < h["mask_iou_input"] < 1.0 and 0.0 <= h["mask_iou"] <= 1.0
    assert s["objective"] == h["mask_iou"]


def test_missing_dataset_is_a_clear_error(tmp_path):
    for exp in ("yolo_sim", "splitter_sim", "refiner_sim"):
        res = run_job(
            "train",
            f"experiment={exp}",
            f"data.root={tmp_path / 'nothing'}",
            f"hydra.run.dir={tmp_path / exp}",
        )
        assert (
            res.returncode == 2 and "nser.generate" in res.stderr and "Traceback" not in res.stderr
        )


def test_experiment_is_required(tmp_path):
    res = run_job("train", f"hydra.run.dir={tmp_path}")
    assert res.returncode != 0 and "experiment" in res.stderr


def test_learned_perception_checkpoint_errors(tmp_path):
    res = run_job("fly", "perception=learned", f"hydra.run.dir={tmp_path / 'a'}")
    assert res.returncode == 2 and "experiment=yolo_sim" in res.stderr
    fake = tmp_path / "y.pt"
    fake.write_bytes(np.zeros(10, np.uint8).tobytes())
    res = run_job(
        "fly",
        "perception=learned",
        f"perception.yolo_weights={fake}",
        f"hydra.run.dir={tmp_path / 'b'}",
    )
    assert res.returncode == 2 and "experiment=splitter_sim" in res.stderr


def test_yolo_extra_runs_listing(tmp_path):
    """data.extra_runs: every n-th frame of the extra roots' train runs joins YOLO's train list."""
    import yaml

    from nser.core.errors import ConfigError, DataError
    from nser.training.tasks import with_extra_runs

    root = tmp_path / "perc"
    root.mkdir()
    (root / "dataset.yaml").write_text(
        yaml.safe_dump({"path": str(root), "train": ["a/images"], "val": ["b/images"]})
    )
    extra = tmp_path / "teach"
    for name, split in (("t0", "train"), ("t1", "val")):
        (extra / "runs" / name / "images").mkdir(parents=True)
        (extra / "runs" / name / "meta.json").write_text(json.dumps({"split": split}))
        for i in range(10):
            (extra / "runs" / name / "images" / f"{i:06d}.jpg").write_bytes(b"")
    out = tmp_path / "out"
    out.mkdir()
    doc = yaml.safe_load(with_extra_runs(root, [str(extra)], 4, out).read_text())
    assert doc["val"] == ["b/images"] and doc["train"][0] == "a/images"
    listed = Path(doc["train"][1]).read_text().split()
    assert [Path(p).name for p in listed] == ["000000.jpg", "000004.jpg", "000008.jpg"]
    assert all("/t0/" in p for p in listed)  # val runs of the extra roots stay out
    with pytest.raises(DataError, match="holds no runs"):
        with_extra_runs(root, [str(tmp_path / "nothing")], 4, out)
    with pytest.raises(ConfigError, match="extra_stride"):
        with_extra_runs(root, [str(extra)], 0, out)
