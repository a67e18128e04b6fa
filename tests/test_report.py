"""The pipeline's report: the headline first (ours beside the paper's), then the plots, then the
long tables; stages without results say so; the HTML page keeps wide tables and plots in bounds."""

from __future__ import annotations

import json

import cv2
import numpy as np

from nser.report.document import build_markdown, to_html
from nser.report.metrics import metrics_document
from nser.report.tables import headline, speedup_line

META = {
    "name": "t",
    "machine": {"cpu": "cpu", "cpu_count": 2},
    "device": "no GPU",
    "preset": "quick",
    "finished": "now",
    "total_min": 1.0,
    "run_min": 1.0,
}
PLANNED = [("goal", "goal"), ("eval_teacher_oracle", "oracle suite"), ("eval_student", "student")]


def _doc(controller: str = "teacher") -> dict:
    flights = [
        {
            "pose": p,
            "status": "hard",
            "success": True,
            "converged": True,
            "error_px": e,
            "iou": 0.65,
            "iou_bbox": 0.62,
            "time_s": 13.0,
            "distance_m": 2.5,
        }  # fmt: skip
        for p in ("up_left", "left")
        for e in (18.0, 19.0)
    ]
    return metrics_document(flights, controller, "oracle", ["up_left", "left"])


def _eval_folder(tmp_path, name: str) -> dict:
    d = tmp_path / name
    d.mkdir()
    (d / "metrics.json").write_text(json.dumps(_doc()))
    for png in ("trajectories.png", "evolution.png"):
        cv2.imwrite(str(d / png), np.zeros((8, 8, 3), np.uint8))
    return {"dir": str(d)}


def test_headline_sets_ours_under_the_papers_rows() -> None:
    text = headline([("Teacher", "teacher", _doc()), ("Student", "student", "not run (x)")])
    rows = [line for line in text.splitlines() if line.startswith("| paper") or "ours" in line]
    assert rows[0] == "| paper: teacher (sim) | not reported | 29.8 | 0.522 | – | – |"
    assert rows[1].startswith("| ours: Teacher | 100 % (4/4) [51, 100] | 18.5 [")
    assert rows[2] == "| paper: student (sim) | not reported | 14.3 | 0.752 | – | – |"
    assert rows[3] == "| ours: Student | **not run (x)** | – | – | – | – |"


def test_speedup_line_beside_the_papers() -> None:
    bench = {
        "speedups": {"cpu": {"student_vs_teacher_full": 13.8, "teacher_roi_vs_teacher_full": 6.8}}
    }
    line = speedup_line(bench)
    assert "ours **13.8×** on cpu (fp32)" in line and "paper: 11× (its GPU)" in line
    assert "teacher_roi" not in line
    assert "ours **not run** (stage `benchmark`)" in speedup_line("not run")


def test_report_opens_with_the_headline_then_plots_then_tables(tmp_path) -> None:
    outputs = {"eval_teacher_oracle": _eval_folder(tmp_path, "eval_teacher_oracle-abc")}
    stages = [
        {
            "name": "eval_teacher_oracle",
            "status": "ran",
            "minutes": 2.0,
            "dir": outputs["eval_teacher_oracle"]["dir"],
            "what": "oracle suite",
            "command": "python -m nser.evaluate",
        },
        {"name": "eval_student", "status": "failed", "minutes": 0.5, "dir": "", "what": "student"},
    ]
    text, images = build_markdown(outputs, stages, META, "a: 1", tmp_path, planned=PLANNED)
    order = [
        text.index(h)
        for h in (
            "## Headline",
            "## Trajectories and evolution",
            "## Closed loop in the twin, per pose",
            "## Stages",
            "## Configuration",
        )
    ]
    assert order == sorted(order)
    head = text[: text.index("## Trajectories")]
    assert "| ours: NSER-IBVS teacher (oracle perception) | 100 % (4/4)" in head
    assert "**not run (stage `eval_teacher_learned`)**" in head
    assert "**failed (stage `eval_student`)**" in head  # a failed stage is not "not run"
    assert "ours **not run** (stage `benchmark`)" in head
    # the two plots of an evaluation in one paragraph (side by side), paths relative
    assert (
        "![eval_teacher_oracle trajectories](eval_teacher_oracle-abc/trajectories.png) "
        "![eval_teacher_oracle evolution](eval_teacher_oracle-abc/evolution.png)"
    ) in text
    assert len(images) == 2
    # every planned stage is listed; the ones without a record are "not run"
    assert "| 1 | goal | **not run** | – | – | goal |" in text
    assert "| 2 | eval_teacher_oracle | ran | 2.0 | `eval_teacher_oracle-abc` |" in text
    assert "| 3 | eval_student | **failed** | 0.5 | – | student |" in text

    page = to_html(text, "t", tmp_path)
    assert page.count("data:image/png;base64,") == 2
    assert page.count('<div class="wide"><table>') == page.count("<table>") > 0
    assert page.index("Headline") < page.index("data:image/png")
    # a cell breaks between a figure and its interval, not inside it
    assert "[51,&nbsp;100]" in page and "100&nbsp;% (4/4)" in page and "not&nbsp;run" in page
