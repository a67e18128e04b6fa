"""Several training seeds: the pipeline's per-seed stages and the mean ± sd over seeds."""

from __future__ import annotations

import json

import pytest
from conftest import run_job

from nser.app import stages
from nser.core.errors import ConfigError
from nser.pipeline import _seed_args, _seeds
from nser.report.seeds import across_seeds, seeds_summary, seeds_table


def _doc(success: float, error: float) -> dict:
    mean = {"success_rate": success, "converged_rate": success, "error_px": error}
    mean |= {"iou_bbox": 0.6, "iou": 0.65, "time_s": 13.0, "distance_m": 2.5}
    return {"controller": "student", "perception": "no perception", "mean": mean, "poses": {}}


def test_across_seeds_is_mean_and_sample_sd() -> None:
    m = across_seeds([14.0, 16.0, 18.0])
    assert m == {"n": 3, "mean": 16.0, "sd": 2.0}  # ddof = 1
    assert across_seeds([5.0, None])["sd"] is None
    assert across_seeds([]) == {"n": 0, "mean": None, "sd": None}


def test_seeds_summary_and_table() -> None:
    by_seed = {
        0: {"Student": _doc(1.0, 14.0), "Teacher": _doc(1.0, 18.6)},
        1: {"Student": _doc(0.9, 16.0), "Teacher": _doc(1.0, 18.6)},
        2: {"Student": _doc(0.95, 18.0)},  # a seed without the teacher stage
    }
    s = seeds_summary(by_seed)
    assert s["Student"]["seeds"] == [0, 1, 2] and s["Teacher"]["seeds"] == [0, 1]
    assert s["Student"]["error_px"]["per_seed"] == {0: 14.0, 1: 16.0, 2: 18.0}
    assert s["Student"]["error_px"]["mean"] == 16.0 and s["Student"]["error_px"]["sd"] == 2.0
    assert s["Teacher"]["error_px"]["sd"] == 0.0
    text = seeds_table(s)
    assert "| Student | 1 | 90.0 | 90.0 | 16.0 |" in text
    assert "| Student | mean ± sd (3) | **95.0 ± 5.0** | **95.0 ± 5.0** | **16.0 ± 2.0** |" in text


def test_seeds_table_shows_each_seeds_interval_over_flights() -> None:
    docs = {s: {"Student": _doc(1.0, 14.0 + s)} for s in (0, 1)}
    docs[0]["Student"]["mean"] |= {"error_px_ci95": [13.5, 14.5], "success_ci95": [0.95, 1.0]}
    s = seeds_summary(docs)
    assert s["Student"]["error_px"]["per_seed_ci95"] == {0: [13.5, 14.5], 1: None}
    text = seeds_table(s)
    assert "| Student | 0 | 100.0 [95.0, 100.0] | 100.0 | 14.0 [13.5, 14.5] |" in text
    assert "| Student | 1 | 100.0 | 100.0 | 15.0 |" in text  # no interval recorded
    assert "| Student | 0 | 100.0 | 100.0 | 14.0 |" in seeds_table(s, intervals=False)


def test_pipeline_seed_options() -> None:
    assert _seeds(None) == [None] and _seeds([0, 1, 2]) == [0, 1, 2]
    for bad in ([], [0, 0], [-1], ["a"], [True]):
        with pytest.raises(ConfigError, match="pipeline.seeds"):
            _seeds(bad)
    by = stages.BY_NAME
    assert _seed_args(by["train_student"], None) == []
    assert _seed_args(by["eval_student"], 2) == []  # evaluations follow their checkpoint
    assert _seed_args(by["train_student"], 2) == ["seed=2"]
    assert _seed_args(by["train_yolo"], 0) == ["seed=0"]
    assert _seed_args(by["train_yolo"], 2) == ["seed=2", "++yolo.seed=2"]


def test_seed_zero_is_the_plain_stage_and_others_are_new_folders() -> None:
    base = ["preset=quick", "experiment=student_pretrain_sim"]
    plain = stages.stage_hash("train", base)
    assert stages.stage_hash("train", [*base, "seed=0"]) == plain  # the same cache
    assert stages.stage_hash("train", [*base, "seed=1"]) != plain


def test_pipeline_with_seeds_writes_per_seed_reports_and_seeds_md(tmp_path) -> None:
    out = tmp_path / "pl"
    small = (
        "pipeline.common=['camera.width=160','camera.height=90','eval.runs_per_pose=1',"
        "'eval.poses=[left,down_right]']"
    )
    r = run_job(
        "pipeline",
        "pipeline.stages=[eval_teacher_oracle]",
        small,
        "pipeline.seeds=[0,1]",
        f"hydra.run.dir={out}",
    )
    assert r.returncode == 0, r.stderr[-3000:]
    recs = json.loads((out / "pipeline.json").read_text())["stages"]
    assert [(s["name"], s["seed"], s["status"]) for s in recs] == [
        ("goal", 0, "ran"),
        ("eval_teacher_oracle", 0, "ran"),
        ("goal", 1, "cached"),  # nothing learned: the same stage for every seed
        ("eval_teacher_oracle", 1, "cached"),
    ]
    for seed in (0, 1):
        assert (
            "| **Mean** | NSER-IBVS teacher (oracle perception) |"
            in (out / f"report_seed{seed}.md").read_text()
        )
    seeds = (out / "seeds.md").read_text()
    assert "| NSER-IBVS teacher (oracle perception) | mean ± sd (2) | **100.0 ± 0.0** |" in seeds
    assert "The same folder for every seed" in seeds
    summary = json.loads((out / "seeds.json").read_text())
    assert summary["NSER-IBVS teacher (oracle perception)"]["seeds"] == [0, 1]
