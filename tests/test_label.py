"""Teacher flights in ``generate`` and teacher-labelling with ``nser.label``."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from conftest import run_job

TINY = ["preset=quick", "camera.width=160", "camera.height=90", "generate.progress=false"]


@pytest.fixture(scope="module")
def teacher_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("teach") / "ds"
    res = run_job(
        "generate", *TINY, "controller=teacher", "generate.teacher.runs_per_pose=1",
        "generate.teacher.val_runs_per_pose=0", "generate.teacher.poses=[left,down_right]",
        "generate.teacher.gimbals=[45]", "generate.teacher.qualities=[low]", f"hydra.run.dir={out}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    return out


def test_teacher_flights_record_frames_and_commands(teacher_runs):
    s = json.loads((teacher_runs / "summary.json").read_text())
    assert s["kind"] == "teacher" and s["runs"] == 2
    for name in ("teacher_left_000", "teacher_down_right_000"):
        run = teacher_runs / "runs" / name
        meta = json.loads((run / "meta.json").read_text())
        assert meta["status"] == "hard" and meta["kind"] == "teacher"
        df = pd.read_csv(run / "frames.csv")
        assert len(df) == meta["n_frames"] > 30
        assert df["cmd_yaw"].abs().max() > 0 and df["valid"].all()
        assert len(list((run / "images").glob("*.jpg"))) == len(df)


def test_label_reproduces_the_recorded_teacher_commands(teacher_runs, tmp_path):
    out = tmp_path / "lab"
    res = run_job("label", f"label.source={teacher_runs}", "camera.width=160", "camera.height=90",
                  "label.progress=false", f"hydra.run.dir={out}")
    assert res.returncode == 0, res.stderr[-3000:]
    labels = pd.read_csv(out / "labels.csv")
    assert {"image", "run", "frame", "cmd_roll", "cmd_pitch", "cmd_yaw", "error_px"} <= set(labels.columns)
    for run, lab in labels.groupby("run"):
        rec = pd.read_csv(teacher_runs / "runs" / run / "frames.csv").set_index("frame").loc[lab["frame"]]
        assert (lab[["cmd_roll", "cmd_pitch", "cmd_yaw"]].to_numpy() == rec[["cmd_roll", "cmd_pitch", "cmd_yaw"]].to_numpy()).all()
    b = json.loads((out / "bounds.json").read_text())["bounds"]
    assert b["cmd_yaw"]["min"] == labels["cmd_yaw"].min() and b["cmd_roll"]["max"] == labels["cmd_roll"].max()
    assert "vx min" in (out / "bounds.md").read_text()
    # resumes: a second run reads the per-run tables back
    res = run_job("label", f"label.source={teacher_runs}", "camera.width=160", "camera.height=90",
                  "label.progress=false", f"hydra.run.dir={out}")
    assert json.loads((out / "summary.json").read_text())["runs_resumed"] == 2


def test_label_skips_frames_without_a_target(tmp_path):
    out = tmp_path / "ds"
    res = run_job("generate", *TINY, "generate.train_runs=1", "generate.val_runs=0", "generate.frames_per_run=12",
                  "generate.gimbals=[30]", f"hydra.run.dir={out}")
    assert res.returncode == 0, res.stderr[-2000:]
    res = run_job("label", f"label.source={out}", "camera.width=160", "camera.height=90", "label.progress=false",
                  f"hydra.run.dir={tmp_path / 'lab'}")
    if res.returncode == 0:
        s = json.loads((tmp_path / "lab" / "summary.json").read_text())
        assert s["labelled"] + s["skipped_no_target"] == s["frames"] == 12
        empty = pd.read_csv(out / "runs" / "train_0000" / "frames.csv")["car_pixels"].lt(4).sum()
        assert s["skipped_no_target"] >= empty
    else:  # no frame of this random flight saw the car: a clear error, not an empty table
        assert "nothing was labelled" in res.stderr


def test_label_needs_a_source(tmp_path):
    res = run_job("label", f"hydra.run.dir={tmp_path}")
    assert res.returncode == 2 and "label.source" in res.stderr
