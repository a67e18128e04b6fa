"""The main pipeline: stage selection, caching by configuration hash, resume, the report."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import run_job

from nser.app import stages
from nser.core.errors import ConfigError

# a list value in an override too: stage commands are printed verbatim (not as rich markup)
SMALL = (
    "pipeline.common=['camera.width=320','camera.height=180','eval.runs_per_pose=1',"
    "'eval.poses=[left,down_right]']"
)


def test_closure_adds_what_stages_need_in_order():
    assert stages.closure(["eval_teacher_oracle"]) == ["goal", "eval_teacher_oracle"]
    got = stages.closure(["finetune"])
    assert got == [
        "goal",
        "teacher_flights",
        "label",
        "train_student",
        "dagger",
        "shifted_flights",
        "label_shifted",
        "finetune",
    ]
    assert stages.closure(list(stages.STAGE_NAMES)) == list(stages.STAGE_NAMES)
    with pytest.raises(ConfigError, match="train_yolo"):
        stages.closure(["train_yolov8"])


@pytest.mark.slow
def test_stage_hash_is_a_hash_of_the_composed_configuration():
    a = stages.stage_hash("evaluate", ["preset=quick"])
    assert a == stages.stage_hash("evaluate", ["preset=quick"])
    assert a != stages.stage_hash("evaluate", ["preset=quick", "eval.seed=1"])
    assert a != stages.stage_hash("fly", ["preset=quick"])
    # the same configuration said two ways is the same stage (the hash is not of the words)
    assert stages.stage_hash("evaluate", ["eval.seed=0"]) == stages.stage_hash("evaluate", [])
    cfg = stages.resolved_config("evaluate", ["preset=quick"])
    assert cfg["eval"]["runs_per_pose"] == 2 and "hydra" not in cfg
    assert stages.resolved_config("evaluate", ["eval.no_such_key=1"]) is None


@pytest.mark.slow
def test_stage_hash_covers_only_the_nodes_the_job_reads():
    """A preset is global: ``preset=quick`` gives every job every other job's nodes. An edit to
    another job's part (the benchmark's list) must not re-run a training; one to its own must."""
    yolo = ["preset=quick", "experiment=yolo_sim", "data.root=/d"]
    base = stages.stage_hash("train", yolo)
    assert stages.stage_hash("train", [*yolo, "benchmark.trials=9"]) == base
    assert stages.stage_hash("train", [*yolo, "yolo.epochs=9"]) != base
    assert stages.stage_hash("train", [*yolo[1:], "preset=paper"]) != base
    assert {"yolo", "data", "trainer"} <= stages.own_keys("train", yolo)
    assert "benchmark" not in stages.own_keys("train", yolo)
    # DAgger runs generate and label with its overrides: their preset nodes are its own
    dagger = stages.stage_hash("dagger", ["preset=quick"])
    assert stages.stage_hash("dagger", ["preset=quick", "benchmark.trials=9"]) == dagger
    assert stages.stage_hash("dagger", ["preset=quick", "generate.frames_per_run=9"]) != dagger
    assert stages.stage_hash("dagger", ["preset=quick", "label.name=x"]) != dagger


def _pipeline(out, *extra):
    r = run_job(
        "pipeline", "pipeline.stages=[eval_teacher_oracle]", SMALL, *extra, f"hydra.run.dir={out}"
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads((out / "pipeline.json").read_text())["stages"]


@pytest.mark.slow
def test_pipeline_caches_resumes_and_reports(tmp_path):
    out = tmp_path / "pl"
    first = _pipeline(out)
    assert [s["name"] for s in first] == ["goal", "eval_teacher_oracle"]
    assert [s["status"] for s in first] == ["ran", "ran"]
    ev = out / first[1]["dir"].rsplit("/", 1)[-1]
    metrics = json.loads((ev / "metrics.json").read_text())
    assert metrics["runs"] == 2 and metrics["mean"]["success_rate"] == 1.0  # closed loop works
    report = (out / "report.md").read_text()
    assert "| **Mean** | NSER-IBVS teacher (oracle perception) |" in report
    assert "goal.png" in report and "trajectories.png" in report
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 3  # images inline: one file to share

    # nothing changed: every stage is cached
    assert [s["status"] for s in _pipeline(out)] == ["cached", "cached"]

    # an interrupted stage (no summary yet) resumes in its folder: finished flights are kept
    flight = next((ev / "flights").glob("*.json"))
    mtime = flight.stat().st_mtime_ns
    (ev / "summary.json").unlink()
    again = _pipeline(out)
    assert [s["status"] for s in again] == ["cached", "resumed"]
    assert flight.stat().st_mtime_ns == mtime

    # a changed configuration is a new folder, never mixed with the old one
    changed = _pipeline(out, "pipeline.overrides.eval_teacher_oracle=['eval.seed=5']")
    assert changed[1]["status"] == "ran" and changed[1]["dir"] != again[1]["dir"]


def test_pipeline_rejects_unknown_stage_names(tmp_path):
    r = run_job("pipeline", "pipeline.stages=[train_yolov8]", f"hydra.run.dir={tmp_path}")
    assert r.returncode == 2 and "train_yolov8" in r.stderr and "train_yolo" in r.stderr
    r = run_job(
        "pipeline", "pipeline.overrides.train_yolov8=['yolo.epochs=1']", f"hydra.run.dir={tmp_path}"
    )
    assert r.returncode != 0 and "train_yolov8" in r.stderr


def test_stage_hash_composes_inside_a_running_hydra_app():
    """The pipeline is a Hydra app itself: composing a stage's config there must work (it once
    fell back to hashing the overrides, so edited config files did not make new folders)."""
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from nser.app.job import CONF_DIR

    outside = stages.resolved_config("generate", ["preset=quick"])
    with initialize_config_dir(str(Path(CONF_DIR).resolve()), version_base="1.3"):
        before = GlobalHydra.instance().hydra
        inside = stages.resolved_config("generate", ["preset=quick"])
        assert GlobalHydra.instance().hydra is before  # the app's state is put back
    assert inside is not None and inside == outside


def test_pipeline_keeps_going_past_a_failed_stage(tmp_path):
    """A failed stage skips the stages that need it; the rest run, the report is written, and
    the pipeline exits non-zero naming what did not finish."""
    out = tmp_path / "pl"
    r = run_job(
        "pipeline",
        "pipeline.stages=[train_splitter,eval_teacher_oracle]",
        "pipeline.overrides.generate=['generate.train_runs=-1']",
        SMALL,
        f"hydra.run.dir={out}",
    )
    assert r.returncode != 0 and "generate" in r.stderr and "train_splitter" in r.stderr
    recs = {
        s["name"]: s["status"] for s in json.loads((out / "pipeline.json").read_text())["stages"]
    }
    assert recs == {
        "generate": "failed",
        "train_splitter": "skipped",
        "goal": "ran",
        "eval_teacher_oracle": "ran",
    }
    report = (out / "report.md").read_text()
    assert "| **Mean** | NSER-IBVS teacher (oracle perception) |" in report
    assert "failed" in report and "skipped" in report
