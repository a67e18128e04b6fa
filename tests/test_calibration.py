"""Calibration files: formats, scaling, the pixel maps and the errors of a degenerate K."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from nser.core.errors import ConfigError
from nser.geometry.calibration import Calibration, load_calibration

K_TXT = "361.76 0 142.07\n0 518.76 144.55\n0 0 1\n"


def test_text_like_the_authors_cam_txt(tmp_path):
    p = tmp_path / "cam.txt"
    p.write_text(K_TXT)
    cal = load_calibration(p, size=(284, 289))
    assert (cal.width, cal.height) == (284, 289)
    assert cal.fx == pytest.approx(361.76) and cal.fy == pytest.approx(518.76)
    assert not cal.has_distortion
    p.write_text("# size: 284 289\n" + K_TXT + "-0.1 0.02 0.001 -0.002 0.0\n")
    cal2 = load_calibration(p)
    assert cal2.dist == pytest.approx((-0.1, 0.02, 0.001, -0.002, 0.0))
    with pytest.raises(ConfigError, match="agree|drop one"):
        load_calibration(p, size=(640, 360))


def test_yaml_json_ros_and_opencv_storage(tmp_path):
    k = [[500.0, 0, 320], [0, 500, 180], [0, 0, 1]]
    (tmp_path / "c.json").write_text(json.dumps({"K": k, "width": 640, "height": 360}))
    (tmp_path / "c.yaml").write_text(
        "image_width: 640\nimage_height: 360\ncamera_matrix: {rows: 3, cols: 3, data: "
        f"{sum(k, [])}}}\ndistortion_coefficients: {{rows: 1, cols: 5, data: [-0.2, 0.05, 0, 0, 0]}}\n"
    )
    fs = cv2.FileStorage(str(tmp_path / "cv.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 360)
    fs.write("camera_matrix", np.array(k))
    fs.write("distortion_coefficients", np.array([[-0.2, 0.05, 0, 0]]))
    fs.release()
    a, b, c = (load_calibration(tmp_path / n) for n in ("c.json", "c.yaml", "cv.yml"))
    assert np.allclose(a.K, k) and np.allclose(b.K, k) and np.allclose(c.K, k)
    assert b.dist[0] == pytest.approx(-0.2) and c.dist[:2] == pytest.approx((-0.2, 0.05))


def test_scaled_and_ideal_intrinsics():
    cal = Calibration(1280, 720, 931.2, 931.2, 640.0, 360.0, (-0.1, 0.0, 0.0, 0.0, 0.0))
    s = cal.scaled(640, 360)
    assert (s.fx, s.fy, s.cx, s.cy) == pytest.approx((465.6, 465.6, 320.0, 180.0))
    assert s.dist == cal.dist
    intr = s.intrinsics()
    assert (intr.width, intr.height, intr.f) == (640, 360, pytest.approx(465.6))


def test_undistort_inverts_distort():
    cal = Calibration(640, 360, 470.0, 460.0, 322.0, 178.0, (-0.25, 0.08, 0.001, -0.0015, 0.0))
    ideal = np.array([[10.0, 20.0], [320.0, 180.0], [600.0, 300.0], [100.0, 340.0]])
    real = cal.distort(ideal)
    assert not np.allclose(real, ideal)  # the model does something
    assert np.allclose(cal.undistort(real), ideal, atol=1e-3)
    # agrees with OpenCV's forward model
    xy = (ideal - [322.0, 178.0]) / 470.0
    cv, _ = cv2.projectPoints(np.c_[xy, np.ones(len(xy))], np.zeros(3), np.zeros(3), cal.K, cal.D)
    assert np.allclose(cv.reshape(-1, 2), real, atol=1e-6)
    assert np.isnan(cal.undistort(np.array([[np.nan, 1.0]]))).all()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("1 2\n3 4\n", "three rows of three"),
        ("0 0 320\n0 500 180\n0 0 1\n", "must be positive"),
        ("-500 0 320\n0 500 180\n0 0 1\n", "must be positive"),
        ("500 0 320\n0 500 180\n0 0 1\n1 2 3\n", "4 or 5"),
        ("nan 0 320\n0 500 180\n0 0 1\n", "non-finite"),
        ("500 0 320\n0 500 180\n1 0 1\n", r"\[0 0 1\]"),
        ("500 0 3200\n0 500 180\n0 0 1\n", "outside"),
        ("500 0 320\n0 500 x\n0 0 1\n", "not a row of numbers"),
    ],
)
def test_degenerate_calibrations_are_config_errors(tmp_path, text, match):
    p = tmp_path / "bad.txt"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_calibration(p, size=(640, 360))


def test_missing_file_and_missing_size(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_calibration(tmp_path / "none.txt")
    (tmp_path / "k.txt").write_text(K_TXT)
    with pytest.raises(ConfigError, match="resolution is not stated"):
        load_calibration(tmp_path / "k.txt")
    (tmp_path / "k.json").write_text(json.dumps({"K": [[1, 0, 0], [0, 1, 0]], "size": [4, 4]}))
    with pytest.raises(ConfigError, match="3x3"):
        load_calibration(tmp_path / "k.json")
