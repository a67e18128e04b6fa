"""Evaluation metrics: success means arrival, 95 % intervals, tables beside the paper's."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from nser.report.metrics import (
    aggregate,
    arrival_px,
    bootstrap_interval,
    final_error,
    flight_metrics,
    log_metrics,
    metrics_document,
    wilson_interval,
)
from nser.report.paper import PAPER_TABLE3_SIM
from nser.report.tables import table3, table3_vs_paper

GOAL = np.array([[300.0, 160.0], [340.0, 160.0], [340.0, 200.0], [300.0, 200.0]])


def flight_log(errors: list[float], dt: float = 1 / 15) -> pd.DataFrame:
    """A log whose keypoints are the goal shifted right so that the error norm is ``errors``."""
    rows = []
    for i, e in enumerate(errors):
        shift = e / math.sqrt(4)  # 4 points shifted by s in u: norm = 2·s
        kp = GOAL + [shift, 0.0] if math.isfinite(e) else np.full((4, 2), np.nan)
        row = {"t": i * dt, "distance": 0.01 * i, "error_px": e}
        for j in range(4):
            row |= {f"kp_u{j}": kp[j, 0], f"kp_v{j}": kp[j, 1]}
            row |= {f"goal_u{j}": GOAL[j, 0], f"goal_v{j}": GOAL[j, 1]}
        rows.append(row)
    return pd.DataFrame(rows)


def test_arrival_threshold_scales_with_width() -> None:
    assert arrival_px(None, 640) == 40.0
    assert arrival_px({}, 320) == 20.0
    assert arrival_px({"hard_px": 30.0}, 1280) == 60.0


def test_final_error_is_the_median_of_the_last_window() -> None:
    df = flight_log([100.0] * 10 + [10.0, 50.0, 20.0, 30.0, 90.0])
    assert final_error(df, 5) == 30.0
    assert math.isnan(final_error(flight_log([10.0, 10.0, np.nan, 10.0, 10.0]), 5))
    assert math.isnan(final_error(flight_log([10.0] * 3), 5))  # shorter than the window


@pytest.mark.parametrize(
    ("status", "errors", "by_rule", "converged", "success"),
    [
        ("hard", [200.0] * 20 + [20.0] * 50, True, True, True),
        # the student rule fired far from the goal: terminated, not arrived
        ("student", [300.0] * 20 + [145.0] * 50, True, False, False),
        ("soft", [60.0] * 60, True, False, False),  # soft: ≤ 80 px, over the hard 40 px
        ("timeout", [20.0] * 60, False, True, False),  # near the goal but no rule ended it
        ("lost", [30.0] * 20 + [np.nan] * 40, False, False, False),
    ],
)
def test_success_means_arrival(status, errors, by_rule, converged, success) -> None:
    m = flight_metrics(flight_log(errors), status, arrival=40.0)
    assert (m["terminated_by_rule"], m["converged"], m["success"]) == (by_rule, converged, success)


def test_unmeasured_error_is_not_judged() -> None:
    """A student on the real drone (no monitor): no error, so neither converged nor success."""
    m = flight_metrics(flight_log([np.nan] * 60), "student", arrival=40.0)
    assert m["terminated_by_rule"] and m["converged"] is None and m["success"] is None
    m = flight_metrics(flight_log([np.nan] * 60), "timeout", arrival=40.0)
    assert m["success"] is False  # no rule ended it: a failure whatever the error
    flights = [
        {"pose": "a", "status": "student", "success": None, "converged": None},
        {"pose": "a", "status": "hard", "success": True, "converged": True},
    ]
    for f in flights:
        f |= {k: 1.0 for k in ("error_px", "iou", "iou_bbox", "time_s", "distance_m")}
    agg = aggregate(flights)
    assert agg["success_judged"] == 1 and agg["success_rate"] == 1.0
    assert agg["terminated_by_rule_judged"] == 2 and agg["terminated_by_rule_rate"] == 1.0


def test_log_metrics_reads_the_written_csv(tmp_path) -> None:
    df = flight_log([200.0] * 20 + [15.0] * 50)
    path = tmp_path / "f.csv"
    path.write_text(df.to_csv(index=False, float_format="%.6g"))
    m = log_metrics(path, "hard", {"hard_px": 40.0}, 320)
    assert m["arrival_px"] == 20.0 and m["success"] and m["error_px"] == pytest.approx(15.0)
    (tmp_path / "empty.csv").write_text("")
    assert log_metrics(tmp_path / "empty.csv", "error", None, 640)["success"] is False


def test_wilson_interval_known_values() -> None:
    lo, hi = wilson_interval(15, 16)
    assert lo == pytest.approx(0.7167, abs=1e-4) and hi == pytest.approx(0.9889, abs=1e-4)
    lo, hi = wilson_interval(80, 80)  # 100 %: the interval still says how sure
    assert hi == 1.0 and lo == pytest.approx(0.9542, abs=1e-4)
    assert wilson_interval(0, 10)[0] == 0.0
    assert wilson_interval(0, 0) is None


def test_bootstrap_interval_is_seeded_and_brackets_the_mean() -> None:
    v = list(np.random.default_rng(1).normal(20.0, 5.0, size=40))
    a, b = bootstrap_interval(v), bootstrap_interval(v)
    assert a == b  # the same flights give the same interval, bit for bit
    assert a[0] < float(np.mean(v)) < a[1]
    assert 0.5 < a[1] - a[0] < 5.0  # about ±1.96·5/√40 = ±1.55
    assert bootstrap_interval([3.0]) is None
    assert bootstrap_interval([2.0, 2.0, None, math.nan]) == [2.0, 2.0]


def test_aggregate_carries_rates_counts_and_intervals() -> None:
    flights = []
    for i in range(10):
        ok = i < 7
        flights.append(
            {
                "pose": "left" if i < 5 else "right",
                "status": "student",
                "terminated_by_rule": True,
                "converged": ok,
                "success": ok,
                "final_error_px": 20.0 if ok else 145.0,
                "error_px": 20.0 + i,
                "iou": 0.7,
                "iou_bbox": 0.6 + 0.01 * i,
                "time_s": 10.0 + i,
                "distance_m": 2.0,
            }
        )
    doc = metrics_document(flights, "student", "no perception", ["left", "right"])
    m = doc["mean"]
    assert (m["success_rate"], m["success_count"], m["success_judged"]) == (0.7, 7, 10)
    assert m["terminated_by_rule_rate"] == 1.0 and m["converged_rate"] == 0.7
    assert m["success_ci95"] == pytest.approx(wilson_interval(7, 10))
    assert m["error_px_ci95"][0] < m["error_px"] < m["error_px_ci95"][1]
    assert doc["poses"]["right"]["success_rate"] == pytest.approx(0.4)
    assert m["status_counts"] == {"student": 10}
    text = table3([doc], ["Student"])
    assert "| **Mean** | Student |" in text
    assert "70 % (7/10) [40, 89]" in text  # success with its Wilson interval
    assert "100 % (10/10)" in text  # ended on a rule
    lo, hi = m["error_px_ci95"]
    assert f"{m['error_px']:.1f} [{lo:.1f}, {hi:.1f}]" in text


def test_old_summaries_without_arrival_fields_still_aggregate() -> None:
    f = {"pose": "a", "status": "hard", "success": True}
    f |= {k: 1.0 for k in ("error_px", "iou", "iou_bbox", "time_s", "distance_m")}
    m = aggregate([f])
    assert m["terminated_by_rule_rate"] == 1.0 and m["converged_rate"] is None
    assert "–" in table3([{"controller": "t", "perception": "o", "poses": {"a": m}, "mean": m}])


def test_paper_rows_are_consistent_with_their_mean() -> None:
    """A typo in the transcribed per-pose rows would show in their mean."""
    for role, rows in PAPER_TABLE3_SIM.items():
        poses = [p for p in rows if p != "mean"]
        assert len(poses) == 8
        for key in ("distance_m", "time_s", "error_px", "iou"):
            mean = np.mean([rows[p][key] for p in poses])
            assert mean == pytest.approx(rows["mean"][key], abs=2e-3), (role, key)
    assert PAPER_TABLE3_SIM["teacher"]["mean"]["error_px"] == 29.756
    assert PAPER_TABLE3_SIM["student"]["mean"]["iou"] == 0.752


def test_table3_beside_the_paper() -> None:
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
    doc = metrics_document(flights, "teacher", "oracle", ["up_left", "left"])
    text = table3_vs_paper([("teacher (oracle)", "teacher", doc), ("student", "student", doc)])
    assert "| **Mean** | paper: teacher (sim) | 4.774 / 22.111 | 29.756 | 0.522 |" in text
    assert "| **Mean** | paper: student (sim) | 4.859 / 23.790 | 14.261 | 0.752 |" in text
    assert "| Up-Left | paper: teacher (sim) | 5.312 / 23.466 | 29.256 | 0.530 |" in text
    assert "| Left | ours: teacher (oracle) |" in text
    assert "axis-aligned" in text  # the note on which definitions match
    with pytest.raises(ValueError, match="roles"):
        table3_vs_paper([("x", "oracle", doc)])
