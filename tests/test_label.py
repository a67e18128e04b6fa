"""Teacher flights in ``generate`` and teacher-labelling with ``nser.label``."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from conftest import run_job

TINY = ["preset=quick", "camera.width=160", "camera.height=90", "generate.progress=false"]


@pytest.fixture(scope="module")
def teacher_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("teach") / "ds"
    res = run_job(
        "generate",
        *TINY,
        "controller=teacher",
        "generate.teacher.runs_per_pose=1",
        "generate.teacher.val_runs_per_pose=0",
        "generate.teacher.poses=[left,down_right]",
        "generate.teacher.gimbals=[45]",
        "generate.teacher.qualities=[low]",
        f"hydra.run.dir={out}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    return out


@pytest.mark.slow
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
        # the quick preset flies train runs with DART noise: the label is the teacher's command
        sent = df[["sent_roll", "sent_pitch", "sent_yaw"]].to_numpy()
        assert (sent != df[["cmd_roll", "cmd_pitch", "cmd_yaw"]].to_numpy()).any(
            axis=1
        ).mean() > 0.5
        assert len(list((run / "images").glob("*.jpg"))) == len(df)


LABEL_ARGS = ["camera.width=160", "camera.height=90", "label.progress=false"]


@pytest.fixture(scope="module")
def labels(teacher_runs, tmp_path_factory):
    out = tmp_path_factory.mktemp("lab") / "labels"
    res = run_job("label", f"label.source={teacher_runs}", *LABEL_ARGS, f"hydra.run.dir={out}")
    assert res.returncode == 0, res.stderr[-3000:]
    return out / "labels.csv"


def test_label_reproduces_the_recorded_teacher_commands(teacher_runs, labels):
    out = labels.parent
    labels = pd.read_csv(labels)
    assert {"image", "run", "frame", "cmd_roll", "cmd_pitch", "cmd_yaw", "error_px"} <= set(
        labels.columns
    )
    for run, lab in labels.groupby("run"):
        rec = (
            pd.read_csv(teacher_runs / "runs" / run / "frames.csv")
            .set_index("frame")
            .loc[lab["frame"]]
        )
        assert (
            lab[["cmd_roll", "cmd_pitch", "cmd_yaw"]].to_numpy()
            == rec[["cmd_roll", "cmd_pitch", "cmd_yaw"]].to_numpy()
        ).all()
    b = json.loads((out / "bounds.json").read_text())["bounds"]
    assert (
        b["cmd_yaw"]["min"] == labels["cmd_yaw"].min()
        and b["cmd_roll"]["max"] == labels["cmd_roll"].max()
    )
    assert "vx min" in (out / "bounds.md").read_text()
    # resumes: a second run reads the per-run tables back
    res = run_job("label", f"label.source={teacher_runs}", *LABEL_ARGS, f"hydra.run.dir={out}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads((out / "summary.json").read_text())["runs_resumed"] == 2


def test_label_with_the_heading_order_reads_the_runs_yaw(teacher_runs, labels, tmp_path):
    """controller.keypoint_order=heading: each frame's yaw from the run's table; on the oracle's
    true order it changes no label."""
    out = tmp_path / "heading"
    res = run_job(
        "label",
        f"label.source={teacher_runs}",
        *LABEL_ARGS,
        "controller.keypoint_order=heading",
        f"hydra.run.dir={out}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    cols = ["run", "frame", "cmd_roll", "cmd_pitch", "cmd_yaw"]
    a, b = pd.read_csv(labels)[cols], pd.read_csv(out / "labels.csv")[cols]
    assert len(a) > 60 and a.equals(b)
    # a compass heading against the goal's own front: the goal named the other end, so the
    # labels hold the goal's end (the flights' rule, nser.flight.session.flight_heading)
    res = run_job(
        "label",
        f"label.source={teacher_runs}",
        *LABEL_ARGS,
        "controller.keypoint_order=heading",
        "goal.heading_deg=180",
        f"hydra.run.dir={tmp_path / 'flipped'}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    c = pd.read_csv(tmp_path / "flipped" / "labels.csv")[cols]
    assert a.equals(c) and "tail" in res.stdout + res.stderr


def test_label_skips_frames_without_a_target(tmp_path):
    out = tmp_path / "ds"
    res = run_job(
        "generate",
        *TINY,
        "generate.train_runs=1",
        "generate.val_runs=0",
        "generate.frames_per_run=12",
        "generate.gimbals=[30]",
        f"hydra.run.dir={out}",
    )
    assert res.returncode == 0, res.stderr[-2000:]
    res = run_job(
        "label",
        f"label.source={out}",
        "camera.width=160",
        "camera.height=90",
        "label.progress=false",
        f"hydra.run.dir={tmp_path / 'lab'}",
    )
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


STUDENT = [
    "trainer.enable_progress_bar=false",
    "data.image_size=64",
    "data.copies=1",
    "data.batch_size=8",
    "data.num_workers=0",
    "data.val_fraction=0.5",
    "model.arch=student_fast",
]


def test_student_pretrain_finetune_and_fly(labels, tmp_path):
    pre = tmp_path / "pre"
    res = run_job(
        "train",
        "experiment=student_pretrain_sim",
        f"data.labels=[{labels}]",
        "trainer.max_epochs=2",
        *STUDENT,
        f"hydra.run.dir={pre}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((pre / "summary.json").read_text())
    ckpt = s["best_checkpoint"]
    assert ckpt and s["epochs"] >= 1 and "val/mae_pcmd" in s["metrics"]
    assert s["data"]["train_runs"] and s["data"]["val_runs"]  # split by run
    assert not set(s["data"]["train_run_ids"]) & set(s["data"]["val_run_ids"])
    # fine-tuning starts from the pretrained checkpoint
    ft = tmp_path / "ft"
    res = run_job(
        "train",
        "experiment=student_finetune_real",
        f"data.labels=[{labels}]",
        f"init_checkpoint={ckpt}",
        "trainer.max_epochs=1",
        *STUDENT,
        f"hydra.run.dir={ft}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads((ft / "summary.json").read_text())["init_checkpoint"] == ckpt
    # the student flies in the twin under its own termination rule, never sending garbage
    fl = tmp_path / "fly"
    res = run_job(
        "fly",
        "controller=student",
        f"ckpt={ckpt}",
        "fly.pose=down_left",
        "camera.width=160",
        "camera.height=90",
        "flight.termination.timeout_s=3",
        f"hydra.run.dir={fl}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    f = json.loads((fl / "summary.json").read_text())
    assert f["controller"] == "student" and f["status"] in ("student", "timeout", "lost")
    df = pd.read_csv(fl / "flight.csv")
    assert df[["cmd_roll", "cmd_pitch", "cmd_yaw"]].abs().max().max() <= 100
    assert df["error_px"].notna().any()  # the oracle monitor measured the image error


def test_a_student_told_the_heading_trains_on_the_labels_and_flies(teacher_runs, labels, tmp_path):
    """The label tables carry each frame's yaw and the car's heading; a student told them
    (model.heading_input=true) trains on them and flies with the goal capture's heading."""
    import numpy as np

    lab = pd.read_csv(labels)
    assert np.isfinite(lab[["yaw", "car_heading"]].to_numpy()).all()
    assert np.abs(lab["car_heading"]).max() < 0.1  # the twin's car points along +x
    for run, part in lab.groupby("run"):
        rec = pd.read_csv(teacher_runs / "runs" / run / "frames.csv").set_index("frame")
        np.testing.assert_allclose(part["yaw"], rec.loc[part["frame"], "drone_yaw"], atol=1e-6)
    pre = tmp_path / "told"
    told = ["model.heading_input=true", f"data.labels=[{labels}]", *STUDENT]
    res = run_job(
        "train",
        "experiment=student_pretrain_sim",
        "trainer.max_epochs=1",
        *told,
        f"hydra.run.dir={pre}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    ckpt = json.loads((pre / "summary.json").read_text())["best_checkpoint"]
    fl = tmp_path / "fly"
    res = run_job(
        "fly",
        "controller=student",
        f"ckpt={ckpt}",
        "fly.pose=left",
        "camera.width=160",
        "camera.height=90",
        "flight.termination.timeout_s=2",
        f"hydra.run.dir={fl}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    df = pd.read_csv(fl / "flight.csv")
    assert df[["cmd_roll", "cmd_pitch", "cmd_yaw"]].abs().max().max() <= 100
    # an image-only table refuses a told student by name; fine-tuning keeps the input
    plain = tmp_path / "plain.csv"
    lab.drop(columns=["yaw", "car_heading"]).to_csv(plain, index=False)
    res = run_job(
        "train",
        "experiment=student_pretrain_sim",
        "model.heading_input=true",
        f"data.labels=[{plain}]",
        *STUDENT,
        f"hydra.run.dir={tmp_path / 'bad'}",
    )
    assert res.returncode == 2 and "car_heading" in res.stderr
    res = run_job(
        "train",
        "experiment=student_finetune_real",
        f"data.labels=[{labels}]",
        f"init_checkpoint={ckpt}",
        *STUDENT,
        f"hydra.run.dir={tmp_path / 'ft'}",
    )
    assert res.returncode == 2 and "model.heading_input=true" in res.stderr


def test_dagger_round_flies_the_student_labels_and_retrains(labels, tmp_path):
    """nser.dagger: the student flies (the teacher by blocks), the teacher's commands are the
    labels, the next student trains on both tables; a second call is all cached."""
    pre = tmp_path / "pre"
    res = run_job(
        "train",
        "experiment=student_pretrain_sim",
        f"data.labels=[{labels}]",
        "trainer.max_epochs=1",
        *STUDENT,
        f"hydra.run.dir={pre}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    ckpt = json.loads((pre / "summary.json").read_text())["best_checkpoint"]
    out = tmp_path / "dagger"
    args = [
        "dagger",
        f"dagger.student={ckpt}",
        f"dagger.labels=[{labels}]",
        "dagger.runs_per_pose=2",
        "dagger.beta=0.5",
        "preset=quick",  # forwarded to the three jobs, as are the ++ overrides
        "++camera.width=160",
        "++camera.height=90",
        "++generate.teacher.poses=[left]",
        "++flight.termination.timeout_s=20",
        "++trainer.max_epochs=1",
        *[f"++{a}" for a in STUDENT],
        f"hydra.run.dir={out}",
    ]
    res = run_job(*args)
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    (r,) = s["rounds"]
    assert s["best_checkpoint"] == r["best_checkpoint"] != ckpt
    assert s["labels"] == [str(labels), r["labels_csv"]] and r["flights"] == 2
    run = next((Path(r["flights_dir"]) / "runs").iterdir())
    meta = json.loads((run / "meta.json").read_text())
    assert meta["spec"]["dagger"]["student"] == ckpt and meta["spec"]["seed"] != 0
    df = pd.read_csv(run / "frames.csv")
    sent = df[["sent_roll", "sent_pitch", "sent_yaw"]].to_numpy()
    assert (sent != df[["cmd_roll", "cmd_pitch", "cmd_yaw"]].to_numpy()).any(axis=1).any()
    tr = json.loads((Path(r["train_dir"]) / "summary.json").read_text())
    assert tr["init_checkpoint"] == ckpt
    steps = sorted(out.glob("round1-*/summary.json"))
    stamps = [f.stat().st_mtime_ns for f in steps]
    again = run_job(*args)
    assert again.returncode == 0, again.stderr[-2000:]
    assert len(steps) == 3 and [f.stat().st_mtime_ns for f in steps] == stamps  # all cached
    # no rounds: the student as given (what pipeline.dagger_rounds=0 evaluates)
    zero = run_job(*args[:-1], "dagger.rounds=0", f"hydra.run.dir={tmp_path / 'zero'}")
    assert zero.returncode == 0, zero.stderr[-2000:]
    z = json.loads((tmp_path / "zero" / "summary.json").read_text())
    assert z["best_checkpoint"] == ckpt and z["rounds"] == []


def test_dagger_refuses_a_missing_student_or_labels(tmp_path, labels):
    res = run_job(
        "dagger",
        "dagger.student=none.ckpt",
        f"dagger.labels=[{labels}]",
        f"hydra.run.dir={tmp_path / 'a'}",
    )
    assert res.returncode == 2 and "dagger.student=none.ckpt" in res.stderr
    ck = tmp_path / "s.ckpt"
    ck.write_bytes(b"x")
    res = run_job(
        "dagger",
        f"dagger.student={ck}",
        "dagger.labels=[no.csv]",
        f"hydra.run.dir={tmp_path / 'b'}",
    )
    assert res.returncode == 2 and "no.csv" in res.stderr and "Traceback" not in res.stderr


def test_finetune_without_real_data_explains_how_to_get_it(tmp_path):
    res = run_job(
        "train",
        "experiment=student_finetune_real",
        "init_checkpoint=x.ckpt",
        f"hydra.run.dir={tmp_path}",
    )
    assert res.returncode == 2
    assert (
        "backend=olympe" in res.stderr
        and "twin_shifted" in res.stderr
        and "Traceback" not in res.stderr
    )


def test_student_controller_needs_a_checkpoint(tmp_path):
    res = run_job("fly", "controller=student", f"hydra.run.dir={tmp_path}")
    assert res.returncode == 2 and "ckpt=PATH" in res.stderr


@pytest.mark.slow
def test_randomised_scenes_are_flown_and_labelled_against_their_own_goal(tmp_path):
    """sim=twin_random: every run is a new car and room, so each teacher flight flies to the
    goal seen in its own scene, and the label job rebuilds that scene from the run's meta to
    label against the same goal (the recorded commands come back); labelled with another sim
    config, the scenes cannot be rebuilt: a clear error, exit 2."""
    ds = tmp_path / "ds"
    res = run_job(
        "generate",
        *TINY,
        "sim=twin_random",
        "controller=teacher",
        "generate.teacher.runs_per_pose=2",
        "generate.teacher.val_runs_per_pose=0",
        "generate.teacher.poses=[left]",
        "generate.teacher.gimbals=[45]",
        "generate.teacher.qualities=[low]",
        "generate.workers=1",
        f"hydra.run.dir={ds}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    metas = [json.loads(p.read_text()) for p in sorted(ds.glob("runs/*/meta.json"))]
    assert len(metas) == 2
    assert metas[0]["scene"]["target"] != metas[1]["scene"]["target"]
    assert metas[0]["goal_points"] != metas[1]["goal_points"]
    out = tmp_path / "labels"
    res = run_job(
        "label", f"label.source={ds}", "sim=twin_random", *LABEL_ARGS, f"hydra.run.dir={out}"
    )
    assert res.returncode == 0, res.stderr[-3000:]
    labels = pd.read_csv(out / "labels.csv")
    assert set(labels["run"]) == {m["name"] for m in metas}
    for run, lab in labels.groupby("run"):
        rec = pd.read_csv(ds / "runs" / run / "frames.csv").set_index("frame").loc[lab["frame"]]
        cols = ["cmd_roll", "cmd_pitch", "cmd_yaw"]
        assert (lab[cols].to_numpy() == rec[cols].to_numpy()).all()
    res = run_job("label", f"label.source={ds}", *LABEL_ARGS, f"hydra.run.dir={tmp_path / 'x'}")
    assert res.returncode == 2
    assert "sim=twin_random" in res.stderr and "generated with" in res.stderr
