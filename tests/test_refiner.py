"""The mask refiner: the degradation that trains it looks like a segmenter's mask, an untrained
refiner returns its input, a few steps learn a correction, and the inference wrapper crops and
pastes as training did and refuses what is not a refiner checkpoint."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from nser.core.errors import ConfigError, DataError
from nser.data.refiner_data import Degradation, degrade_mask, refiner_crop
from nser.models.refiner import MaskRefiner, RefinerModule, refiner_loss
from nser.perception.refine import NetRefiner
from nser.perception.yolo import mask_iou, refine_kwargs


def _car(h: int = 90, w: int = 120) -> np.ndarray:
    """A body with two wheels below it, 3 px of floor between the wheels."""
    m = np.zeros((h, w), np.uint8)
    cv2.ellipse(m, (60, 40), (26, 14), 0, 0, 360, 1, -1)
    m[50:58, 40:47] = 1
    m[50:58, 50:57] = 1  # the floor at columns 47–49 between the wheels, under the body
    return m.astype(bool)


def test_degradation_is_seeded_soft_and_segmenter_like():
    truth = _car()
    a = degrade_mask(truth, np.random.default_rng(3))
    b = degrade_mask(truth, np.random.default_rng(3))
    assert a.dtype == np.float32 and a.shape == truth.shape and np.array_equal(a, b)
    assert 0.0 <= a.min() and a.max() <= 1.0 and ((a > 0.05) & (a < 0.95)).any()  # soft edges
    ious = [mask_iou(degrade_mask(truth, np.random.default_rng(i)) > 0.5, truth) for i in range(40)]
    assert 0.7 < np.mean(ious) < 0.97 and max(ious) < 1.0
    # a close always drawn bridges the floor between the wheels, as YOLO's masks do
    bridge = Degradation(close_px=3, p_close=1.0, p_open=0.0, grow_px=0.0, shift_px=0.0, stride=1)
    filled = degrade_mask(truth, np.random.default_rng(0), bridge) > 0.5
    gap = np.zeros_like(truth)
    gap[54:58, 47:50] = True
    assert not (truth & gap).any() and (filled & gap).sum() >= 0.7 * gap.sum()


def test_degradation_takes_the_dark_floor_next_to_the_car_not_the_bright():
    truth = _car()
    rgb = np.full(truth.shape + (3,), 180, np.uint8)
    shadow = cv2.dilate(truth.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool) & ~truth
    shadow[:, :60] = False  # the car's shadow falls to its right
    rgb[shadow] = 40
    rgb[truth] = (30, 160, 40)
    d = Degradation(
        close_px=0, open_px=0, shadow_px=4, p_shadow=1.0, grow_px=0, shift_px=0, stride=1
    )
    took = degrade_mask(truth, np.random.default_rng(0), d, rgb) > 0.5
    extra = took & ~truth
    assert extra.any() and shadow[extra].mean() > 0.9  # what it takes is the dark floor
    assert np.array_equal(degrade_mask(truth, np.random.default_rng(0), d) > 0.5, truth)


def test_degradation_config_is_checked():
    assert Degradation.from_config({"sharpness": [4, 8]}).sharpness == (4.0, 8.0)
    for bad, key in (
        ({"blur": 1}, "unknown keys"),
        ({"p_close": 1.5}, "p_close"),
        ({"p_shadow": -0.1}, "p_shadow"),
        ({"sharpness": [8, 4]}, "sharpness"),
        ({"grow_px": -1}, "grow_px"),
        ({"stride": 0.5}, "stride"),
    ):
        with pytest.raises(ConfigError, match=key):
            Degradation.from_config(bad)


def test_untrained_refiner_returns_its_input_and_a_few_steps_correct_it():
    torch.manual_seed(0)
    truth = torch.from_numpy(_car(64, 64)[None, None].astype(np.float32))
    prob = torch.from_numpy(degrade_mask(_car(64, 64), np.random.default_rng(1))[None, None])
    image = torch.rand(1, 3, 64, 64) * 0.2 + truth * 0.6  # the car brighter than the floor
    net = MaskRefiner().eval()
    with torch.no_grad():
        out = net(torch.cat([image, prob], 1))
    assert out.shape == (1, 1, 64, 64)
    assert torch.equal(out > 0, prob > 0.5)  # the head starts from the input's own logit
    net.train()
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    first = None
    for _ in range(40):
        loss = refiner_loss(net(torch.cat([image, prob], 1)), truth)["loss"]
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.6 * first
    with pytest.raises(ValueError, match="B×4×H×W"):
        net(torch.zeros(1, 3, 8, 8))


def _checkpoint(tmp_path, roi_size: int = 48):
    module = RefinerModule(roi_size=roi_size)
    path = tmp_path / "refiner.ckpt"
    torch.save(
        {
            "state_dict": module.state_dict(),
            "hyper_parameters": dict(module.hparams),
            "pytorch-lightning_version": "2.5.0",
        },
        path,
    )
    return path


def test_net_refiner_crops_and_pastes_as_training_did(tmp_path):
    ref = NetRefiner(_checkpoint(tmp_path))
    assert ref.roi_size == 48 and ref.roi_margin == pytest.approx(0.15)
    truth = _car()
    rgb = np.zeros(truth.shape + (3,), np.uint8)
    rgb[truth] = (200, 40, 30)
    logits = np.where(truth, 6.0, -6.0).astype(np.float32)
    out = ref(rgb, logits)  # untrained: its input, through the crop and paste
    assert out.dtype == bool and out.shape == truth.shape and mask_iou(out, truth) > 0.9
    assert not ref(rgb, np.full(truth.shape, -5.0, np.float32)).any()  # nothing seen, nothing
    image, p, box = refiner_crop(rgb, 1 / (1 + np.exp(-logits)), 48, 0.15)
    assert image.shape == (48, 48, 3) and p.shape == (48, 48) and box[2] - box[0] == box[3] - box[1]
    assert refine_kwargs({"checkpoint": str(tmp_path / "refiner.ckpt")})["refiner"] is not None
    assert refine_kwargs(None)["refiner"] is None


def test_net_refiner_refuses_a_missing_or_foreign_checkpoint(tmp_path):
    with pytest.raises(DataError, match="mask_refine.checkpoint=.*does not exist.*refiner_sim"):
        NetRefiner(tmp_path / "none.ckpt")
    bad = tmp_path / "bad.ckpt"
    bad.write_text("not a checkpoint")
    with pytest.raises(DataError, match="not a mask refiner"):
        NetRefiner(bad)
