"""The keypoint order that keeps the car's heading (controller.keypoint_order=heading): the
geometry on exact projections, the controller's reordering and the closed loop it rescues."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import yaml
from conftest import CONF
from test_flight import _resolve, job_config

from nser.core.errors import ConfigError, DataError
from nser.flight.controllers import TeacherController
from nser.flight.goal import load_goal_heading, save_goal
from nser.flight.loop import FlightOptions, fly
from nser.flight.session import build_session, configured_heading
from nser.geometry.camera import Intrinsics, camera_rotation, world_to_camera
from nser.geometry.heading import front_heading, ground_offsets, heading_shift, wrap_angle
from nser.geometry.obb import clockwise
from nser.perception.base import Observation, PerceptionResult

INTR = Intrinsics.from_hfov(640, 360)
PITCH = math.radians(45.0)
ALTITUDE = 1.1
# a car's footprint on the ground, front along +x: front-left, front-right, back-right, back-left
CAR = np.array([[0.2, 0.1, 0.0], [0.2, -0.1, 0.0], [-0.2, -0.1, 0.0], [-0.2, 0.1, 0.0]])


def _poses() -> dict[str, tuple[float, float, float]]:
    twin = yaml.safe_load((CONF / "sim" / "twin.yaml").read_text())
    poses = {k: (v["x"], v["y"], v["yaw_deg"]) for k, v in twin["poses"].items()}
    g = twin["goal"]
    return {**poses, "goal": (g["x"], g["y"], g["yaw_deg"])}


def _view(x: float, y: float, yaw_deg: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The car's corners seen from (x, y, yaw): (clockwise on screen, true front-first order)."""
    yaw = math.radians(yaw_deg)
    uv = INTR.project(world_to_camera(CAR, [x, y, ALTITUDE], camera_rotation(yaw, PITCH)))
    cw = clockwise(uv)
    start = int(np.argmin(np.linalg.norm(cw - uv[0], axis=1)))  # the front-left corner
    return cw, np.roll(cw, -start, axis=0), yaw


@pytest.mark.parametrize("name", list(_poses()))
def test_heading_shift_names_the_true_front_from_every_pose(name):
    cw, truth, yaw = _view(*_poses()[name])
    assert front_heading(truth, INTR, yaw, PITCH) == pytest.approx(0.0, abs=1e-6)
    for k in range(4):  # whatever order the perception gave
        given = np.roll(truth, k, axis=0)
        for compass_error in (0.0, math.radians(40), -math.radians(40)):
            s = heading_shift(given, INTR, yaw + compass_error, PITCH, 0.0)
            assert np.allclose(np.roll(given, -s, axis=0), truth), (k, compass_error)
    # the heading of a car turned by 90° is found as well
    assert heading_shift(truth, INTR, yaw, PITCH, math.pi / 2) in (1, 3)


def test_ground_offsets_and_headings_outside_the_ground():
    # the principal point of a camera tilted 45° meets the ground one height ahead
    g = ground_offsets([[INTR.cx, INTR.cy]], INTR, 0.0, PITCH)
    assert g == pytest.approx(np.array([[1.0, 0.0]]))
    # a level camera sees the ground only below the principal point: a box above it has no heading
    box = np.array([[300.0, 100.0], [340.0, 100.0], [340.0, 150.0], [300.0, 150.0]])
    assert front_heading(box, INTR, 0.0, 0.0) is None
    assert heading_shift(box, INTR, 0.0, 0.0, 0.0) is None
    assert wrap_angle(3 * math.pi) == pytest.approx(-math.pi)


class _Fixed:
    """A perception that sees the same keypoints in every frame."""

    needs_rgb = False

    def __init__(self, kp: np.ndarray) -> None:
        self.kp = kp

    def reset(self) -> None:
        pass

    def __call__(self, obs: Observation) -> PerceptionResult:
        return PerceptionResult(self.kp.copy(), rule="parts")


def _teacher_cfg(order: str) -> dict:
    cfg = _resolve(job_config("fly", f"controller.keypoint_order={order}"))
    return cfg["controller"]


def test_controller_reorders_to_the_heading_and_keeps_the_order_without_a_yaw():
    _, goal, _ = _view(*_poses()["goal"])
    _, truth, yaw = _view(*_poses()["left"])
    swapped = np.roll(truth, 2, axis=0)
    args = (INTR, goal, _teacher_cfg("heading"), ALTITUDE, 45.0)
    ctrl = TeacherController(_Fixed(swapped), *args, heading=0.0)
    d = ctrl(Observation(t=0.0, pose={"yaw": yaw}))
    assert np.allclose(d.keypoints, truth) and ctrl.reordered == 1
    assert ctrl.last.rule == "heading"
    d = ctrl(Observation(t=0.1, pose=None))  # no telemetry: the perception's order stands
    assert np.allclose(d.keypoints, swapped) and ctrl.unanchored == 1
    plain = TeacherController(
        _Fixed(swapped), INTR, goal, _teacher_cfg("perception"), ALTITUDE, 45.0, heading=0.0
    )
    assert np.allclose(plain(Observation(t=0.0, pose={"yaw": yaw})).keypoints, swapped)
    with pytest.raises(ConfigError, match="keypoint_order=heading needs the car's heading"):
        TeacherController(_Fixed(swapped), *args)
    with pytest.raises(ConfigError, match="keypoint_order"):
        TeacherController(
            _Fixed(swapped), INTR, goal, {**args[2], "keypoint_order": "front"}, ALTITUDE, 45.0
        )


def test_goal_heading_in_files_and_config(tmp_path):
    assert configured_heading({"heading_deg": 90}) == pytest.approx(-math.pi / 2)
    assert configured_heading({"heading_deg": None}) is None
    with pytest.raises(ConfigError, match="goal.heading_deg"):
        configured_heading({"heading_deg": "north"})
    _, goal, _ = _view(*_poses()["goal"])
    path = save_goal(tmp_path / "goal.json", goal, INTR, 0.25, source="test")
    assert load_goal_heading(path) == pytest.approx(0.25)
    assert load_goal_heading(save_goal(tmp_path / "old.json", goal, INTR)) is None
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"points": goal.tolist(), "heading": "front"}))
    with pytest.raises(DataError, match="bad.json.*'heading'"):
        load_goal_heading(bad)


class _SwapAfterGoal:
    """A splitter that names the other end in flight than at the goal capture: the held-out
    car's failure (docs/perception.md), made exact from the oracle."""

    def __init__(self, inner) -> None:
        self.inner, self.needs_rgb = inner, inner.needs_rgb

    def reset(self) -> None:
        self.inner.reset()

    def __call__(self, obs: Observation) -> PerceptionResult:
        res = self.inner(obs)
        if res.keypoints is None:
            return res
        return replace(res, keypoints=np.roll(res.keypoints, 2, axis=0))


@pytest.mark.slow
def test_heading_order_brings_a_flight_with_a_swapped_split_to_the_goal():
    base = ["camera.width=320", "camera.height=180", "flight.termination.timeout_s=20"]
    out = {}
    for order in ("perception", "heading"):
        cfg = _resolve(job_config("fly", *base, f"controller.keypoint_order={order}"))
        s = build_session(cfg)
        try:
            assert s.goal_heading == pytest.approx(0.0, abs=0.02)  # the twin's car faces +x
            s.controller.perception = _SwapAfterGoal(s.controller.perception)
            res = fly(
                s.backend,
                s.controller,
                s.goal,
                cfg["flight"],
                "left",
                1,
                FlightOptions(monitor=s.monitor),
            )
            out[order] = (res.status, s.backend.goal_distance()[0], s.controller.reordered)
        finally:
            s.backend.close()
    # the paper's order flies to the image of the goal with the ends exchanged: the car's far side
    assert out["perception"][1] > 1.0, out
    assert out["heading"][0] == "hard" and out["heading"][1] < 0.25 and out["heading"][2] > 10, out


def test_evaluation_flights_count_the_frames_the_heading_reordered(tmp_path):
    from nser import evaluate

    cfg = _resolve(
        job_config(
            "evaluate", "camera.width=160", "camera.height=90", "controller.keypoint_order=heading"
        )
    )
    summary = evaluate.fly_one(cfg, "left", 0, str(tmp_path))
    assert summary["status"] == "hard"
    assert summary["reordered_frames"] == 0 and summary["unanchored_frames"] == 0  # the oracle
    plain = _resolve(job_config("evaluate", "camera.width=160", "camera.height=90"))
    assert "reordered_frames" not in evaluate.fly_one(plain, "left", 0, str(tmp_path))


def test_flight_heading_keeps_the_end_the_goal_named(caplog):
    from nser.flight.session import flight_heading

    twin = {"sim": {"car": {"yaw_deg": 0.0}}}
    assert flight_heading(0.3, None, twin, real=False) == 0.3  # the twin: the goal's own
    assert flight_heading(0.3, None, twin, real=True) is None  # a real drone needs the compass
    assert flight_heading(None, 1.0, twin, real=True) == 1.0
    assert flight_heading(0.1, 1.0, twin, real=True) == 1.0  # the goal named the nose
    with caplog.at_level("WARNING"):
        turned = flight_heading(math.pi - 0.1, 1.0, twin, real=True)  # it named the tail
    assert turned == pytest.approx(wrap_angle(1.0 + math.pi)) and "tail" in caplog.text
    turned_car = {"sim": {"car": {"yaw_deg": 180.0}}}
    assert flight_heading(math.pi - 0.1, 1.0, turned_car, real=True) == 1.0
    assert flight_heading(math.pi, 0.0, twin, real=False) == pytest.approx(-math.pi)


def test_label_heading_follows_the_flights_rule(tmp_path):
    """``nser.label`` holds the end the goal named, as the flights do: a goal file whose front
    heads at the twin car's tail with ``goal.heading_deg`` given labels real runs at the nose's
    heading turned by 180°; twin runs take the goal's own heading."""
    from nser.label import _Goals

    intr = Intrinsics.from_hfov(320, 180, 69.0)
    goal = tmp_path / "goal.json"
    pts = np.array([[100.0, 80.0], [140.0, 80.0], [140.0, 120.0], [100.0, 120.0]])
    save_goal(goal, pts, intr, heading=math.pi - 0.1)  # the capture named the car's tail
    base = {"goal": {"file": str(goal), "heading_deg": None}, "sim": {"car": {"yaw_deg": 0.0}}}
    assert _Goals(base, {}).heading(intr, 45.0, real=False) == pytest.approx(math.pi - 0.1)
    assert _Goals(base, {}).heading(intr, 45.0, real=True) is None
    compass = {**base, "goal": {"file": str(goal), "heading_deg": 90.0}}
    nose = configured_heading(compass["goal"])
    assert _Goals(compass, {}).heading(intr, 45.0, real=True) == pytest.approx(
        wrap_angle(nose + math.pi)
    )


def test_perceval_heading_order_scores_the_box_the_heading_flight_flies_on(tmp_path):
    """A perception that swaps front and back on every frame: in the paper's order its keypoints
    are off by the car's length; in the heading order (anchored at the true front with the
    frame's recorded yaw and gimbal) they are the true ones. A frame whose run recorded no yaw
    keeps the perception's order and is counted as unanchored."""
    import cv2
    import pandas as pd

    from nser.data.ground_truth import read_truth
    from nser.data.runs import RunWriter
    from nser.geometry.obb import PART_BACK, PART_FRONT
    from nser.perception.evaluation import Prediction, evaluate, read_rgb
    from nser.sim.twin import Twin

    cam = dict(yaml.safe_load((CONF / "camera" / "anafi.yaml").read_text()), width=320, height=180)
    twin = Twin(yaml.safe_load((CONF / "sim" / "twin.yaml").read_text()), cam, quality="low")
    twin.set_gimbal(45)
    run = tmp_path / "runs" / "r0"
    writer = RunWriter(run, image_format="png")
    parts = {}
    for x, y, yaw in [(-1.12, 0.0, 0.0), (-1.0, 0.5, -0.5), (-0.8, -0.6, 0.7), (-1.3, 0.2, -0.2)]:
        f = twin.render(x, y, 1.1, yaw)
        assert f.mask.sum() > 200
        i = writer.add(f.rgb, f.part, {"drone_yaw": yaw, "gimbal_deg": 45.0})
        parts[i] = f.part
    intr = twin.intr
    twin.close()
    writer.finish({"intrinsics": intr.to_dict(), "gimbal_deg": 45.0})
    table = pd.read_csv(run / "frames.csv")
    table.loc[3, "drone_yaw"] = np.nan  # the last frame: no yaw recorded
    table.to_csv(run / "frames.csv", index=False)

    truths = read_truth(run)
    assert [t.view is not None for t in truths] == [True, True, True, False]
    assert truths[1].view.yaw == pytest.approx(-0.5) and truths[1].view.pitch_down == pytest.approx(
        math.radians(45)
    )
    by_frame = {cv2.resize(read_rgb(t.image), (8, 8)).tobytes(): int(t.name) for t in truths}

    def swapped(rgb):
        part = parts[by_frame[cv2.resize(rgb, (8, 8)).tobytes()]]
        flip = np.where(part == PART_FRONT, PART_BACK, np.where(part == PART_BACK, PART_FRONT, 0))
        return Prediction(part > 0, 0.9, flip.astype(np.uint8))

    paper = evaluate(truths, swapped, worst=0)
    held = evaluate(truths, swapped, worst=0, keypoint_order="heading")
    errs_paper = [r["keypoint_error_px"] for r in paper.rows]
    errs_held = [r["keypoint_error_px"] for r in held.rows]
    assert min(errs_paper) > 10  # a swap costs the car's length
    assert max(errs_held[:3]) < 1e-6 and errs_held[3] == pytest.approx(errs_paper[3])
    assert [r["keypoint_anchored"] for r in held.rows] == [True, True, True, False]
    assert held.summary["unanchored_frames"] == 1 and held.summary["keypoint_order"] == "heading"
    assert "unanchored_frames" not in paper.summary

    # without a splitter the heading order still orders the mask's box (a frame with no yaw:
    # no keypoints), and an unknown order is refused
    def mask_only(rgb):
        return Prediction(parts[by_frame[cv2.resize(rgb, (8, 8)).tobytes()]] > 0, 0.9)

    bare = evaluate(truths, mask_only, worst=0, keypoint_order="heading")
    assert [r["keypoint_error_px"] is not None for r in bare.rows] == [True, True, True, False]
    assert max(r["keypoint_error_px"] for r in bare.rows[:3]) < 1e-6
    with pytest.raises(ConfigError, match="keypoint_order"):
        evaluate(truths, mask_only, keypoint_order="nearest")
