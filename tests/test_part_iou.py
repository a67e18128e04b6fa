"""Per-part IoU in the perception evaluation: front/back of the predicted part map against the
true one, a miss counting 0 where a splitter ran, absent where none did."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from nser.data.ground_truth import Truth
from nser.geometry.obb import PART_BACK, PART_FRONT
from nser.perception.evaluation import (
    Prediction,
    evaluate_frame,
    jitter_mask,
    nearest_parts,
    part_ious,
    summarise,
)

H, W = 64, 96


def _truth_parts() -> np.ndarray:
    part = np.zeros((H, W), np.uint8)
    part[20:40, 20:40] = PART_BACK
    part[20:40, 40:60] = PART_FRONT
    return part


@pytest.fixture
def truth(tmp_path) -> Truth:
    part = _truth_parts()
    cv2.imwrite(str(tmp_path / "m.png"), (part > 0).astype(np.uint8) * 255)
    cv2.imwrite(str(tmp_path / "p.png"), part)
    return Truth(
        tmp_path / "f.jpg",
        np.array([20.0, 20.0, 60.0, 40.0]),
        (),
        tmp_path / "m.png",
        tmp_path / "p.png",
    )


def _rows(truth: Truth, preds: list[Prediction | None]) -> list[dict]:
    rgb = np.zeros((H, W, 3), np.uint8)
    return [evaluate_frame(truth, rgb, p, min_gt_pixels=10).row for p in preds]


def test_part_iou_of_exact_swapped_and_shifted_parts(truth):
    part = _truth_parts()
    swapped = np.where(part == PART_FRONT, PART_BACK, np.where(part == PART_BACK, PART_FRONT, 0))
    shifted = np.roll(part, 4, axis=1)
    rows = _rows(
        truth,
        [
            Prediction(part > 0, 0.9, part),
            Prediction(part > 0, 0.9, swapped.astype(np.uint8)),
            Prediction(shifted > 0, 0.9, shifted),
            None,
        ],
    )
    assert rows[0]["part_iou"] == pytest.approx(1.0)
    assert rows[1]["part_iou"] == pytest.approx(0.0)
    # each 20×20 part moved 4 px: overlap 16 columns, union 24
    assert rows[2]["iou_front"] == pytest.approx(16 / 24) and rows[2]["part_iou"] == pytest.approx(
        16 / 24
    )
    assert rows[3]["part_iou"] is None and rows[3]["has_parts"]
    s = summarise(rows, lambda w: 10.0)
    assert s["part_frames"] == 4
    assert s["part_iou"] == pytest.approx((1 + 0 + 16 / 24 + 0) / 4)  # the miss counts 0
    assert s["part_iou_detected"] == pytest.approx((1 + 0 + 16 / 24) / 3)
    assert s["iou_front"] == pytest.approx(s["iou_back"])
    assert part_ious(part, part) == {"iou_front": 1.0, "iou_back": 1.0, "part_iou": 1.0}


def test_no_part_iou_without_a_splitter(truth):
    part = _truth_parts()
    rows = _rows(truth, [Prediction(part > 0, 0.9, None), None])
    s = summarise(rows, lambda w: 10.0)
    assert s["part_iou"] is None and s["part_frames"] == 0
    assert s["mask_iou"] == pytest.approx(0.5)


def test_the_best_split_of_a_wrong_mask_follows_the_true_one():
    part = _truth_parts()
    car = part > 0
    assert np.array_equal(nearest_parts(car, part), part)  # the true mask: the true parts
    grown, shrunk = jitter_mask(car, 2, grow=True), jitter_mask(car, 2, grow=False)
    assert grown.sum() > car.sum() > shrunk.sum() > 0 and (grown >= car).all()
    assert np.array_equal(jitter_mask(car, 0, grow=True), car)
    for m in (grown, shrunk):
        best = nearest_parts(m, part)
        assert np.array_equal(best > 0, m)  # a partition of the mask given
        assert np.array_equal(best[m & car], part[m & car])  # the truth where both agree
        # what the mask costs: the best split scores about the mask's own IoU, never above 1
        assert 0.7 < part_ious(best, part)["part_iou"] < 1.0
    only_front = np.where(part == PART_FRONT, PART_FRONT, 0).astype(np.uint8)
    assert (nearest_parts(grown, only_front)[grown] == PART_FRONT).all()
    assert not nearest_parts(np.zeros_like(car), part).any()
