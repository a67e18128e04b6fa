"""The installed environment: offline settings, the headless OpenCV build."""

from __future__ import annotations

import os
from pathlib import Path


def test_offline_environment_is_set_on_import():
    import nser  # noqa: F401

    assert os.environ["YOLO_OFFLINE"] == "1"
    assert os.environ["YOLO_AUTOINSTALL"] == "false"
    assert os.environ["NO_ALBUMENTATIONS_UPDATE"] == "1"
    assert (Path(os.environ["YOLO_CONFIG_DIR"]) / "Arial.ttf").is_file()


def test_cv2_is_the_headless_build():
    import cv2

    gui = [
        line for line in cv2.getBuildInformation().splitlines() if line.strip().startswith("GUI:")
    ]
    assert gui and gui[0].split(":", 1)[1].strip() == "NONE", gui
