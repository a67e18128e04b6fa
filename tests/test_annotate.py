"""The annotation tool: the projection split rule, batch mode, and the local web page."""

from __future__ import annotations

import json
import threading
import urllib.request

import cv2
import numpy as np
import pytest
from conftest import run_job

from nser.annotate import Annotator, make_server
from nser.geometry.obb import PART_BACK, PART_FRONT
from nser.geometry.split import split_by_front_point


def synthetic_run(tmp_path, n=3):
    run = tmp_path / "real_run"
    (run / "images").mkdir(parents=True)
    (run / "masks").mkdir()
    for i in range(n):
        img = np.full((90, 160, 3), 60, np.uint8)
        mask = np.zeros((90, 160), np.uint8)
        cv2.rectangle(mask, (40 + 5 * i, 30), (100 + 5 * i, 60), 255, -1)  # 61 × 31 px car
        img[mask > 0] = (30, 30, 200)
        cv2.imwrite(str(run / "images" / f"{i:06d}.png"), img)
        cv2.imwrite(str(run / "masks" / f"{i:06d}.png"), mask)
    return run


def test_split_rule_on_a_synthetic_mask():
    mask = np.zeros((60, 100), bool)
    mask[20:40, 20:80] = True  # centroid (49.5, 29.5)
    part = split_by_front_point(mask, (95, 30))  # front to the right
    assert np.array_equal(part > 0, mask)
    assert (part[:, 50:80][mask[:, 50:80]] == PART_FRONT).all()
    assert (part[:, 20:49][mask[:, 20:49]] == PART_BACK).all()
    # a diagonal click splits along the perpendicular through the centroid
    part = split_by_front_point(mask, (49.5 + 10, 29.5 + 10))
    assert part[39, 79] == PART_FRONT and part[20, 20] == PART_BACK
    assert not split_by_front_point(np.zeros((5, 5), bool), (1, 1)).any()


def test_batch_mode_writes_parts_in_the_twin_format(tmp_path):
    run = synthetic_run(tmp_path)
    res = run_job(
        "annotate",
        f"annotate.source={run}",
        "annotate.front_point=[150,45]",
        f"hydra.run.dir={tmp_path / 'o'}",
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["written"] == 3
    for i in range(3):
        part = cv2.imread(str(run / "parts" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        mask = cv2.imread(str(run / "masks" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED) > 0
        assert np.array_equal(part > 0, mask) and (part == PART_FRONT).sum() > 0
        ys, xs = np.nonzero(part == PART_FRONT)
        yb, xb = np.nonzero(part == PART_BACK)
        assert xs.mean() > xb.mean()


def test_missing_masks_is_a_clear_error(tmp_path):
    (tmp_path / "r" / "images").mkdir(parents=True)
    res = run_job(
        "annotate",
        f"annotate.source={tmp_path / 'r'}",
        "annotate.front_point=[1,1]",
        f"hydra.run.dir={tmp_path / 'o'}",
    )
    assert res.returncode == 2 and "masks/" in res.stderr


def test_web_page_click_saves_a_part_map(tmp_path):
    run = synthetic_run(tmp_path, n=2)
    ann = Annotator(run)
    server = make_server(ann, "127.0.0.1", 0)  # any free port on loopback
    port = server.server_address[1]
    t = threading.Thread(target=server.serve_forever, args=(0.02,), daemon=True)
    t.start()
    try:
        page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10).read().decode()
        assert "Click the FRONT" in page
        png = urllib.request.urlopen(f"http://127.0.0.1:{port}/frame/0.png", timeout=10).read()
        assert png[:4] == b"\x89PNG"
        req = urllib.request.Request(
            f"http://127.0.0.1:{port}/annotate",
            data=json.dumps({"i": 0, "x": 20, "y": 45}).encode(),
            headers={"Content-Type": "application/json"},
            method="POST",
        )
        reply = json.loads(urllib.request.urlopen(req, timeout=10).read())
        assert reply["next"] == 1
        part = cv2.imread(str(run / "parts" / "000000.png"), cv2.IMREAD_UNCHANGED)
        ys, xs = np.nonzero(part == PART_FRONT)
        assert xs.mean() < np.nonzero(part == PART_BACK)[1].mean()  # front clicked on the left
    finally:
        server.shutdown()
        server.server_close()


@pytest.mark.parametrize("bad", ["annotate.front_point=[1]"])
def test_bad_front_point(tmp_path, bad):
    run = synthetic_run(tmp_path, n=1)
    res = run_job("annotate", f"annotate.source={run}", bad, f"hydra.run.dir={tmp_path / 'o'}")
    assert res.returncode == 2 and "front_point" in res.stderr
