"""The YOLO mask refinement: the guided filter moves a blurred, shifted mask onto the image's
edges, and the logits predictor reproduces ultralytics' own masks."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from nser.perception.refine import guided_filter, refine_mask
from nser.perception.yolo import mask_iou


def _scene(h: int = 90, w: int = 120):
    """A red 'car' rectangle on a grey textured floor, and its true mask."""
    rng = np.random.default_rng(0)
    rgb = np.clip(rng.normal(120, 6, (h, w, 3)), 0, 255).astype(np.uint8)
    truth = np.zeros((h, w), bool)
    truth[30:62, 40:90] = True
    rgb[truth] = (200, 40, 30)
    return rgb, truth


def _blurred_logits(truth: np.ndarray, shift: int = 1) -> np.ndarray:
    """What a low-resolution mask head gives: a dilated, blurred version of the truth."""
    grown = cv2.dilate(truth.astype(np.uint8), np.ones((2 * shift + 1,) * 2, np.uint8))
    soft = cv2.GaussianBlur(grown.astype(np.float32), (0, 0), 2.5)
    soft = np.clip(soft, 1e-4, 1 - 1e-4)
    return np.log(soft / (1 - soft))


def test_guided_filter_snaps_a_blurred_mask_onto_the_edges():
    rgb, truth = _scene()
    logits = _blurred_logits(truth)
    box = np.array([35.0, 25.0, 95.0, 67.0])
    raw = refine_mask(rgb, logits, box, radius=0)
    fine = refine_mask(rgb, logits, box, radius=3, eps=1e-3)
    assert mask_iou(raw, truth) < 0.93  # the ≈ 1 px over-segmentation we correct
    assert mask_iou(fine, truth) > 0.98
    # flat guide: the filter is a plain smoothing and keeps a constant map constant
    p = np.full((20, 30), 0.3, np.float32)
    assert np.allclose(guided_filter(np.zeros((20, 30, 3)), p, 2, 1e-3), 0.3, atol=1e-5)


def test_refine_mask_stays_inside_the_grown_box_and_checks_shapes():
    rgb, truth = _scene()
    logits = np.full(truth.shape, 5.0)  # 'car' everywhere
    m = refine_mask(rgb, logits, np.array([40.0, 30.0, 50.0, 40.0]), radius=0, margin=4)
    assert m[26:44, 36:54].all() and m.sum() == 18 * 18
    with pytest.raises(ValueError, match="must be"):
        guided_filter(np.zeros((5, 5)), np.zeros((5, 5)), 1, 1e-3)


def test_mask_logits_threshold_to_ultralytics_masks():
    """Our logits, thresholded at 0 and cropped to the box, are ultralytics' own retina masks
    (the predictor that keeps them is this plus ultralytics' own box scaling and filtering)."""
    import torch
    from ultralytics.utils import ops

    from nser.perception.yolo import mask_logits

    g = torch.Generator().manual_seed(0)
    proto = torch.nn.functional.avg_pool2d(torch.randn(1, 32, 40, 40, generator=g), 5, 1, 2)[0]
    coeffs = torch.randn(3, 32, generator=g) * 4
    boxes = torch.tensor([[10.0, 5.0, 150.0, 110.0], [0, 0, 160, 120], [40, 20, 90, 70]])
    frame = (120, 160)  # letterboxed to 160×160: 20 px of padding above and below
    theirs = ops.process_mask_native(proto, coeffs, boxes, frame).numpy() > 0
    logits = mask_logits(proto, coeffs, (160, 160), frame)
    ours = ops.crop_mask((logits > 0).to(torch.uint8), boxes).numpy() > 0
    assert logits.shape == (3, 120, 160)
    # both are bilinear, in one step (ours) or two (theirs): they may differ only near the level set
    sure = np.abs(logits.numpy()) > 1.0
    assert theirs.any() and (ours == theirs)[sure].all()
    assert (ours != theirs).mean() < 0.002


def test_logits_predictor_is_one_class():
    """ultralytics rebuilds its predictor (≈ 60 ms) whenever it is handed a different class."""
    from nser.perception.yolo import _logits_predictor

    assert _logits_predictor() is _logits_predictor()


def test_segmenter_refine_arguments_are_checked():
    from nser.core.errors import ConfigError
    from nser.perception.yolo import YoloSegmenter

    with pytest.raises(ConfigError, match="mask_refine.radius"):
        YoloSegmenter("yolo11n-seg.yaml", refine_radius=-1)
    with pytest.raises(ConfigError, match="mask_refine.eps"):
        YoloSegmenter("yolo11n-seg.yaml", refine_eps=0.0)
