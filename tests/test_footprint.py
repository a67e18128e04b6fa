"""The car's size prior: a mask's area on the ground, and the search's instance choice that
weighs it against the confidence (``perception.footprint``)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import yaml
from conftest import CONF

from nser.core.errors import ConfigError
from nser.geometry.camera import Intrinsics, camera_rotation, world_to_camera
from nser.geometry.footprint import FOOTPRINT_SIGMA, GroundView, ground_area, size_penalty
from nser.perception.base import Observation
from nser.perception.learned import LearnedPerception
from nser.perception.yolo import pick_instance

INTR = Intrinsics.from_hfov(640, 360)


def _ground_rect(pitch_deg: float, yaw: float, w: float, h_: float, height: float = 1.1):
    """The mask of a w × h_ m rectangle on the ground where the camera looks."""
    p = math.radians(pitch_deg)
    cam = np.array([-1.0, -0.5, height])
    ahead = height / math.tan(p) if pitch_deg < 90 else 0.0
    c = cam[:2] + ahead * np.array([math.cos(yaw), math.sin(yaw)])
    corners = np.array(
        [
            [c[0] + sx * w / 2, c[1] + sy * h_ / 2, 0.0]
            for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
    )
    uv = INTR.project(world_to_camera(corners, cam, camera_rotation(yaw, p)))
    m = np.zeros((INTR.height, INTR.width), np.uint8)
    cv2.fillPoly(m, [np.round(uv).astype(np.int32)], 1)
    return m > 0


@pytest.mark.parametrize("pitch", [30, 45, 60, 90])
@pytest.mark.parametrize("yaw", [0.0, 1.0])
def test_ground_area_of_a_patch_on_the_floor_from_any_tilt_and_yaw(pitch, yaw):
    mask = _ground_rect(pitch, yaw, 0.4, 0.3)
    assert ground_area(mask, INTR, math.radians(pitch), 1.1) == pytest.approx(0.12, rel=0.05)
    # the same patch twice as far below: the same area (it scales with the height squared)
    assert ground_area(mask, INTR, math.radians(pitch), 2.2) == pytest.approx(0.48, rel=0.05)


def test_ground_area_of_nothing_and_of_pixels_above_the_horizon():
    assert ground_area(np.zeros((360, 640), bool), INTR, math.radians(45), 1.1) == 0.0
    sky = np.zeros((360, 640), bool)
    sky[:5, 300:310] = True  # 45° tilt, 65° field: the top rows look above the horizon
    assert ground_area(sky, INTR, math.radians(10), 1.1) == math.inf


def test_size_penalty_and_the_instance_choice():
    pen = size_penalty([0.05, 0.10, 0.0, math.inf], 0.05)
    assert pen[0] == 0 and pen[1] == pytest.approx(math.log(2) ** 2 / (2 * FOOTPRINT_SIGMA**2))
    assert np.isinf(pen[2:]).all()
    boxes = np.array([[10, 10, 30, 20], [150, 80, 190, 100]], float)
    conf = np.array([0.6, 0.75])  # a mat outscores the car
    areas = np.array([0.05, 0.20])  # ... and is four times its size on the ground
    assert pick_instance(boxes, conf) == 1
    assert pick_instance(boxes, conf, size_penalty=size_penalty(areas, 0.05)) == 0
    # a car-sized mat more confident than the car still wins: the prior weighs, it does not veto
    assert pick_instance(boxes, conf, size_penalty=size_penalty([0.05, 0.055], 0.05)) == 1
    # a last box wins over the prior (the window's search follows the car it had)
    assert pick_instance(boxes, conf, (150, 80, 190, 100), size_penalty(areas, 0.05)) == 1
    # no instance of a finite size (all above the horizon): the most confident
    assert pick_instance(boxes, conf, size_penalty=np.array([np.inf, np.inf])) == 1


def test_learned_perception_gives_the_segmenter_the_frames_view():
    """With the prior configured the segmenter is called with the frame's camera: the gimbal
    the controller set and the drone's height from the pose; without a height, no view."""
    seen = []

    def segmenter(rgb, view=None):
        seen.append(view)
        return None

    p = LearnedPerception(segmenter, None, 640, intr=INTR)
    rgb = np.zeros((360, 640, 3), np.uint8)
    p(Observation(0.0, rgb, pose={"z": 1.1, "yaw": 0.0}))  # no gimbal yet: no view
    p.set_gimbal(45)
    p(Observation(0.0, rgb, pose={"z": 1.1, "yaw": 0.0}))
    p(Observation(0.0, rgb))  # no pose: no view
    assert seen[0] is None and seen[2] is None
    assert seen[1] == GroundView(INTR, math.radians(45), 1.1)
    # without the prior the segmenter keeps its one-argument call
    plain = LearnedPerception(lambda rgb: None, None, 640)
    plain.set_gimbal(45)
    assert plain(Observation(0.0, rgb, pose={"z": 1.1})).keypoints is None


@pytest.mark.parametrize("area", [0, -0.1, float("nan")])
def test_a_footprint_that_is_no_area_is_refused(area):
    from nser.perception.yolo import YoloSegmenter

    with pytest.raises(ConfigError, match="perception.footprint.area_m2"):
        YoloSegmenter("missing.pt", footprint_m2=area)
    with pytest.raises(ConfigError, match="perception.footprint.sigma"):
        YoloSegmenter("missing.pt", footprint_m2=0.05, footprint_sigma=0)


def test_perceval_gives_a_sized_predictor_each_frames_camera(tmp_path):
    """A run that recorded the camera's height: perceval hands a predictor that uses the view
    the frame's ground view (intrinsics, gimbal, height); one that does not, none."""
    from nser.data.ground_truth import read_truth
    from nser.data.runs import RunWriter
    from nser.perception.evaluation import SegmenterPredictor, evaluate
    from nser.sim.twin import Twin

    cam = dict(yaml.safe_load((CONF / "camera" / "anafi.yaml").read_text()), width=160, height=90)
    twin = Twin(yaml.safe_load((CONF / "sim" / "twin.yaml").read_text()), cam, quality="low")
    twin.set_gimbal(45)
    writer = RunWriter(tmp_path / "runs" / "r0", image_format="png")
    f = twin.render(-1.12, 0.0, 1.1, 0.0)
    writer.add(f.rgb, f.part, {"drone_yaw": 0.0, "gimbal_deg": 45.0, "cam_z": 1.1})
    intr = twin.intr
    twin.close()
    writer.finish({"intrinsics": intr.to_dict(), "gimbal_deg": 45.0})
    truths = read_truth(tmp_path / "runs" / "r0")
    seen = []

    def segmenter(rgb, view=None):
        seen.append(view)
        return SimpleNamespace(mask=f.part > 0, confidence=0.9)

    evaluate(truths, SegmenterPredictor(segmenter, uses_view=True), worst=0)
    evaluate(truths, SegmenterPredictor(segmenter), worst=0)
    assert seen[0] == GroundView(intr, math.radians(45), 1.1) and seen[1] is None
    # the racecar's own mask covers a few hundredths of a square metre (a 0.5 m mat: 0.25)
    assert 0.01 < ground_area(f.part > 0, intr, math.radians(45), 1.1) < 0.1
