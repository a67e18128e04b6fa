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


def test_yolo_experiment_trains_offline_and_reports_mask_iou(tiny_data, tmp_path):
    out = tmp_path / "yolo"
    res = run_job(
        "train",
        "experiment=yolo_sim",
        f"data.root={tiny_data}",
        "yolo.epochs=1",
        "yolo.imgsz=64",
        "yolo.batch=4",
        "yolo.workers=0",
        f"hydra.run.dir={out}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert (out / "yolo" / "weights" / "last.pt").is_file()
    assert {"mask_iou", "detection_rate", "frames"} <= set(s["held_out"]) and s["held_out"][
        "frames"
    ] > 0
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
        "trainer.progress_bar=false",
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
        "trainer.progress_bar=false",
        f"hydra.run.dir={out}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads((out / "summary.json").read_text())["epochs"] == 3


def test_missing_dataset_is_a_clear_error(tmp_path):
    for exp in ("yolo_sim", "splitter_sim"):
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
