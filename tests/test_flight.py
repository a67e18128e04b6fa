"""Closed loop in the twin: a short low-resolution flight converges; goal files; the fly and
evaluate jobs write what they promise."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from conftest import CONF, run_job
from omegaconf import OmegaConf

from nser.core.errors import ConfigError, DataError
from nser.flight.goal import load_goal
from nser.flight.loop import FlightOptions, fly
from nser.flight.session import build_session
from nser.geometry.camera import Intrinsics
from nser.report.metrics import arrival_px, flight_metrics


def job_config(job: str, *overrides: str) -> dict:
    """Compose a job's config like Hydra does (without running it)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name=job, overrides=list(overrides))
    return OmegaConf.to_container(cfg, resolve=False)


def _resolve(cfg: dict) -> dict:
    cfg.pop("hydra", None)
    return OmegaConf.to_container(OmegaConf.create(cfg), resolve=True)


@pytest.mark.parametrize("pose", ["left", "front_right"])
@pytest.mark.slow
def test_short_low_resolution_flight_converges(pose):
    cfg = _resolve(job_config("fly", "camera.width=320", "camera.height=180"))
    s = build_session(cfg)
    try:
        opts = FlightOptions(monitor=s.monitor)
        res = fly(s.backend, s.controller, s.goal, cfg["flight"], pose, 1, opts)
        final = s.backend.goal_distance()
    finally:
        s.backend.close()
    df = pd.DataFrame(res.rows)
    m = flight_metrics(df, res.status, arrival_px(cfg["flight"]["termination"], 320))
    assert res.status == "hard", res.status
    assert m["converged"] and m["success"] and m["final_error_px"] <= 20.0  # 40 px at 640
    assert m["error_px"] < 15.0  # 30 px at 640 → 15 px at 320
    assert m["iou"] > 0.5
    assert (
        final[0] < 0.25 and abs(final[1]) < 12.0
    )  # the twin's truth: near the goal pose (coarse pixels at 320)
    # keypoint order never flips: the front-left corner moves smoothly frame to frame
    kp = df[["kp_u0", "kp_v0"]].to_numpy()
    jumps = np.linalg.norm(np.diff(kp, axis=0), axis=1)
    assert np.nanmax(jumps) < 12.0
    assert (
        df["cmd_roll"].abs().max() <= 100
        and np.isfinite(df[["v_x", "v_y", "w_z"]].to_numpy()).all()
    )


def test_goal_file_of_wrong_shape_is_a_clear_error(tmp_path):
    bad = tmp_path / "goal.json"
    bad.write_text(json.dumps({"points": [[1, 2], [3, 4], [5, 6]]}))
    with pytest.raises(DataError, match=r"shape \(4, 2\)"):
        load_goal(bad, Intrinsics.from_hfov(640, 360))
    good = tmp_path / "g2.json"
    good.write_text(json.dumps({"points": [[10, 20], [30, 20], [30, 40], [10, 40]], "width": 320}))
    assert load_goal(good, Intrinsics.from_hfov(640, 360))[1, 0] == pytest.approx(60.0)


def test_fly_job_with_goal_file_error_and_video(tmp_path):
    bad = tmp_path / "goal.json"
    bad.write_text("[1, 2]")
    res = run_job("fly", f"goal.file={bad}", f"hydra.run.dir={tmp_path / 'a'}")
    assert res.returncode == 2 and "goal file" in res.stderr and "Traceback" not in res.stderr
    out = tmp_path / "b"
    res = run_job(
        "fly",
        "fly.pose=down_left",
        "camera.width=160",
        "camera.height=90",
        "fly.video=true",
        f"hydra.run.dir={out}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "hard" and s["success"] and s["frames"] > 50
    assert (out / "flight.mp4").stat().st_size > 10_000
    df = pd.read_csv(out / "flight.csv")
    assert {
        "t",
        "x",
        "y",
        "yaw",
        "cmd_roll",
        "cmd_pitch",
        "cmd_yaw",
        "error_px",
        "kp_u0",
        "goal_v3",
    } <= set(df.columns)


def test_evaluate_job_writes_metrics_table_and_plots(tmp_path):
    out = tmp_path / "ev"
    args = [
        "camera.width=160",
        "camera.height=90",
        "eval.runs_per_pose=1",
        "eval.poses=[left,down_right]",
        "eval.progress=false",
        f"hydra.run.dir={out}",
    ]
    res = run_job("evaluate", *args)
    assert res.returncode == 0, res.stderr[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["controller"] == "teacher" and m["perception"] == "oracle" and m["runs"] == 2
    assert set(m["poses"]) == {"left", "down_right"}
    for M in [*m["poses"].values(), m["mean"]]:
        assert {
            "runs",
            "success_rate",
            "error_px",
            "iou",
            "iou_bbox",
            "time_s",
            "distance_m",
            "status_counts",
        } <= set(M)
    assert m["mean"]["success_rate"] == 1.0
    assert "| Left | NSER-IBVS (oracle) |" in (out / "table.md").read_text()
    for png in ("trajectories.png", "evolution.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    # a re-run into the same folder resumes: nothing is flown again
    res = run_job("evaluate", *args)
    assert res.returncode == 0
    assert json.loads((out / "metrics.json").read_text())["mean"] == m["mean"]


def test_unknown_eval_pose(tmp_path):
    res = run_job("evaluate", "eval.poses=[sideways]", f"hydra.run.dir={tmp_path}")
    assert res.returncode == 2 and "sideways" in res.stderr


def test_disturbance_is_piecewise_constant_reproducible_and_clamped():
    from nser.flight.disturbance import CommandDisturbance, DisturbanceConfig

    cfg = DisturbanceConfig.from_config({"std": [6, 3, 8], "hold_steps": 4})
    a, b = CommandDisturbance(cfg, 7), CommandDisturbance(cfg, 7)
    zero = np.zeros(3, np.int64)
    sa = np.array([a(zero) for _ in range(40)])
    assert np.array_equal(sa, np.array([b(zero) for _ in range(40)]))
    assert sa.dtype == np.int64 and (sa[:4] == sa[0]).all() and not (sa == sa[0]).all()
    assert np.abs(sa).max(axis=0)[2] > np.abs(sa).max(axis=0)[1]  # per-axis std
    big = CommandDisturbance(DisturbanceConfig((500.0, 0.0, 0.0), 1), 0)
    assert all(abs(big(np.array([90, 0, 0]))[0]) <= 100 for _ in range(20))
    assert not DisturbanceConfig.from_config(None).active
    with pytest.raises(ConfigError, match="disturbance.std"):
        DisturbanceConfig.from_config({"std": [1, -1, 0]})
    with pytest.raises(ConfigError, match="hold_steps"):
        DisturbanceConfig.from_config({"std": [1, 1, 1], "hold_steps": 0})


@pytest.mark.slow
def test_disturbed_teacher_flight_still_converges_and_logs_both_commands():
    """DART data collection: the sent command is noisy, the recorded one is the teacher's."""
    from nser.flight.disturbance import CommandDisturbance, DisturbanceConfig

    cfg = _resolve(job_config("fly", "camera.width=320", "camera.height=180"))
    s = build_session(cfg)
    noise = CommandDisturbance(DisturbanceConfig((6.0, 3.0, 8.0), 5), seed=3)
    try:
        opts = FlightOptions(disturbance=noise)
        res = fly(s.backend, s.controller, s.goal, cfg["flight"], "left", 1, opts)
    finally:
        s.backend.close()
    df = pd.DataFrame(res.rows)
    assert res.status == "hard", res.status
    sent = df[["sent_roll", "sent_pitch", "sent_yaw"]].to_numpy()
    cmd = df[["cmd_roll", "cmd_pitch", "cmd_yaw"]].to_numpy()
    assert (sent != cmd).any(axis=1).mean() > 0.5


@pytest.mark.slow
def test_record_every_renders_colour_only_for_recorded_frames():
    """Data collection renders colour (most of a twin flight's time) for the frames it keeps."""
    cfg = _resolve(job_config("fly", "camera.width=320", "camera.height=180"))
    s = build_session(cfg)
    observed, recorded = [], []
    observe = s.backend.observe

    def spy(rgb: bool):
        observed.append(rgb)
        return observe(rgb)

    s.backend.observe = spy
    try:
        res = fly(
            s.backend,
            s.controller,
            s.goal,
            cfg["flight"],
            "left",
            1,
            FlightOptions(
                on_frame=lambda obs, d, row: recorded.append((row["t"], obs.rgb is not None)),
                record_rgb=True,
                record_every=3,
            ),
        )
        with pytest.raises(ConfigError, match="record_every"):
            FlightOptions(record_every=0)
    finally:
        s.backend.close()
    assert res.status == "hard", res.status
    n = len(res.rows)
    assert [t for t, _ in recorded] == [r["t"] for r in res.rows[::3]]
    assert all(has_rgb for _, has_rgb in recorded)
    assert observed[:n] == [i % 3 == 0 for i in range(n)]  # the oracle teacher needs no colour


@pytest.mark.slow
def test_monitor_goal_truth_measures_arrival_against_the_oracle_goal(tmp_path):
    """A goal whose front/back order is swapped: the controller's goal vs the oracle's own."""
    base = ["camera.width=320", "camera.height=180", "flight.termination.timeout_s=0.5"]
    s = build_session(_resolve(job_config("fly", *base)))
    true_goal = s.goal.copy()
    s.backend.close()
    flipped = np.roll(true_goal, 2, axis=0)
    goal_file = tmp_path / "goal.json"
    goal_file.write_text(json.dumps({"points": flipped.tolist(), "width": 320}))
    for which, ref in (("controller", flipped), ("truth", true_goal)):
        cfg = _resolve(
            job_config("fly", *base, f"goal.file={goal_file}", f"flight.monitor_goal={which}")
        )
        s = build_session(cfg)
        try:
            assert np.allclose(s.goal, flipped)
            opts = FlightOptions(monitor=s.monitor, monitor_goal=s.monitor_goal)
            res = fly(s.backend, s.controller, s.goal, cfg["flight"], "left", 1, opts)
        finally:
            s.backend.close()
        row = res.rows[0]
        kp = np.array([[row[f"kp_u{i}"], row[f"kp_v{i}"]] for i in range(4)])
        assert row["error_px"] == pytest.approx(float(np.linalg.norm(ref - kp)), rel=1e-6)
