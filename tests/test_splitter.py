"""Mask splitter: network size and shapes, loss terms and schedule, ROI crop/paste, run-format
data, a tiny training run and inference from its checkpoint.

The data are synthetic runs in the run format (a two-coloured rotated "car" on noise: the front
half red, the back half blue), so that a few CPU steps can learn the split.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import lightning as L
import numpy as np
import pytest
import torch

from nser.core.errors import ConfigError, DataError
from nser.data.splitter_data import (
    MASK_INTERP,
    SplitterDataModule,
    SplitterDataset,
    crop_resize,
    paste_back,
    prepare_input,
    principal_roi,
    roi_box,
    unwarp_roi,
    warp_roi,
)
from nser.geometry.obb import PART_BACK, PART_FRONT
from nser.models import count_parameters
from nser.models.splitter import (
    LossSchedule,
    MaskSplitter,
    SplitterLoss,
    SplitterModule,
    direction_prior,
    front_direction,
)
from nser.perception.splitter import SplitterPredictor

H, W = 48, 64


@contextmanager
def one_thread() -> Iterator[None]:
    """Tiny convolutions run faster on one thread, and far faster on a busy shared CPU (two
    OpenMP threads contending with other processes made a step 15× slower)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def synthetic_frame(rng: np.random.Generator, h: int = H, w: int = W):
    """RGB uint8, mask bool, parts uint8 of a rotated rectangle split along its long axis."""
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    cx, cy = rng.uniform(0.35, 0.65) * w, rng.uniform(0.35, 0.65) * h
    a = rng.uniform(0, 2 * np.pi)
    half_len, half_wid = rng.uniform(0.18, 0.26) * h, rng.uniform(0.10, 0.14) * h
    u = (xx - cx) * np.cos(a) + (yy - cy) * np.sin(a)
    v = -(xx - cx) * np.sin(a) + (yy - cy) * np.cos(a)
    mask = (np.abs(u) <= half_len) & (np.abs(v) <= half_wid)
    parts = np.where(mask, np.where(u >= 0, PART_FRONT, PART_BACK), 0).astype(np.uint8)
    rgb = rng.integers(90, 150, size=(h, w, 3)).astype(np.uint8)
    rgb[parts == PART_FRONT] = (200, 40, 40)
    rgb[parts == PART_BACK] = (40, 40, 200)
    return rgb, mask, parts


def write_run(
    run: Path, split: str, n: int, seed: int, empty: tuple[int, ...] = (), with_parts: bool = True
) -> Path:
    rng = np.random.default_rng(seed)
    for sub in ("images", "masks") + (("parts",) if with_parts else ()):
        (run / sub).mkdir(parents=True, exist_ok=True)
    for i in range(n):
        rgb, mask, parts = synthetic_frame(rng)
        if i in empty:
            mask[:] = False
            parts[:] = 0
        name = f"{i:06d}"
        cv2.imwrite(str(run / "images" / f"{name}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(run / "masks" / f"{name}.png"), mask.astype(np.uint8) * 255)
        if with_parts:
            cv2.imwrite(str(run / "parts" / f"{name}.png"), parts)
    meta = {"complete": True, "split": split, "n_frames": n, "image_format": "png"}
    (run / "meta.json").write_text(json.dumps(meta))
    return run


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    """A dataset root: train runs of 6 frames (one with an empty mask) and one val run of 4."""
    base = tmp_path_factory.mktemp("splitter") / "ds"
    write_run(base / "runs" / "train_0000", "train", 5, seed=1, empty=(2,))
    write_run(base / "runs" / "train_0001", "train", 5, seed=2)
    write_run(base / "runs" / "val_0000", "val", 4, seed=3)
    return base


# --- network --------------------------------------------------------------------------------


def test_parameter_count_matches_the_paper():
    n = count_parameters(MaskSplitter())
    assert abs(n - 1.93e6) / 1.93e6 < 0.03, n


@pytest.mark.parametrize("shape", [(1, 4, 37, 53), (2, 4, 64, 64), (1, 4, 18, 33)])
def test_forward_keeps_any_input_size(shape):
    net = MaskSplitter().eval()
    with torch.no_grad(), one_thread():
        out = net(torch.rand(shape))
    assert out.shape == (shape[0], 2, *shape[2:])
    with pytest.raises(ValueError):
        net(torch.rand(1, 3, 16, 16))


def test_global_context_predicts_a_direction_and_keeps_any_input_size():
    net = MaskSplitter(context="global").eval()
    x = torch.rand(2, 4, 37, 53)
    x[:, 3] = (x[:, 3] > 0.5).float()
    with torch.no_grad(), one_thread():
        logits, direction = net.forward_with_direction(x)
        assert torch.equal(net(x), logits)
    assert logits.shape == (2, 2, 37, 53) and direction.shape == (2, 2)
    assert MaskSplitter().forward_with_direction(x)[1] is None
    with pytest.raises(ConfigError, match="model.context"):
        MaskSplitter(context="local")


def test_front_direction_and_its_prior_point_from_back_to_front():
    mask, target = hand_built()  # front = the left half of the square
    want, valid = front_direction(target)
    assert valid.tolist() == [True]
    assert torch.allclose(want, torch.tensor([[-1.0, 0.0]]), atol=1e-6)
    one_part = target.clone()
    one_part[:, 1] = 0
    assert front_direction(one_part)[1].tolist() == [False]
    prior = direction_prior(mask, torch.tensor([[-3.0, 0.0]]), 16, 16)[0, 0]
    assert (prior[target[0, 0] > 0] > 0).all() and (prior[target[0, 1] > 0] < 0).all()
    assert (prior[mask[0, 0] == 0] == 0).all()


def test_direction_term_is_zero_for_the_true_direction_and_two_for_its_opposite():
    mask, target = hand_built()
    logits = logits_of(target[:, 0], target[:, 1])
    loss = SplitterLoss()
    assert loss(logits, target, mask)["direction"].item() == 0.0  # no direction head
    right = loss(logits, target, mask, direction=torch.tensor([[-2.0, 0.0]]))
    wrong = loss(logits, target, mask, direction=torch.tensor([[2.0, 0.0]]))
    assert right["direction"].item() == pytest.approx(0.0, abs=1e-6)
    assert wrong["direction"].item() == pytest.approx(2.0, abs=1e-6)
    assert wrong["loss"].item() == pytest.approx(right["loss"].item() + 2.0, abs=1e-5)


# --- loss and schedule ----------------------------------------------------------------------


def hand_built():
    """A 16×16 mask (rows 4..11, cols 4..11) with front = its left half, back = its right half."""
    mask = torch.zeros(1, 1, 16, 16)
    mask[..., 4:12, 4:12] = 1
    front = torch.zeros(1, 16, 16)
    front[:, 4:12, 4:8] = 1
    back = mask[:, 0] - front
    target = torch.stack([front, back], dim=1)
    return mask, target


def logits_of(front: torch.Tensor, back: torch.Tensor) -> torch.Tensor:
    return torch.stack([front, back], dim=1) * 40 - 20  # 1 → +20, 0 → −20


def test_loss_terms_react_to_each_kind_of_error():
    loss = SplitterLoss()
    mask, target = hand_built()
    perfect = loss(logits_of(target[:, 0], target[:, 1]), target, mask)
    for key in ("partition", "overlap", "coverage"):
        assert perfect[key].item() < 1e-6, key
    assert perfect["bce_front"].item() < 1e-6 and perfect["bce_back"].item() < 1e-6

    both = loss(logits_of(mask[:, 0], mask[:, 0]), target, mask)  # every mask pixel in both
    assert both["overlap"].item() == pytest.approx(64 / 256, abs=1e-4)
    assert both["partition"].item() > 0.2  # 1 + 1 ≠ 1 inside the mask

    spill = target[:, 0].clone()
    spill[:, 0:4, :] = 1  # front claims rows outside the mask
    outside = loss(logits_of(spill, target[:, 1]), target, mask)
    assert outside["coverage"].item() == pytest.approx(64 / 256, abs=1e-4)
    assert outside["overlap"].item() < 1e-6

    missing = loss(logits_of(target[:, 0], torch.zeros_like(target[:, 1])), target, mask)
    assert missing["partition"].item() == pytest.approx(32 / 256, abs=1e-4)
    assert missing["coverage"].item() == pytest.approx(32 / 256, abs=1e-4)
    assert missing["bce_back"].item() > 1.0

    w = {"bce": 0.5, "partition": 2.0, "overlap": 3.0, "coverage": 4.0}
    t = loss(logits_of(mask[:, 0], mask[:, 0]), target, mask, w)
    expect = 0.5 * (t["bce_front"] + t["bce_back"]) + 2 * t["partition"]
    expect = expect + 3 * t["overlap"] + 4 * t["coverage"]
    assert t["loss"].item() == pytest.approx(expect.item(), rel=1e-6)


def test_schedule_ramps_from_bce_to_the_constraints():
    s = LossSchedule(warmup_epochs=4)
    start = {"bce": 1.0, "partition": 0.0, "overlap": 0.0, "coverage": 0.0, "direction": 1.0}
    assert s.weights(0) == start
    mid = {"bce": 1.0, "partition": 0.5, "overlap": 0.25, "coverage": 0.25, "direction": 1.0}
    assert s.weights(2) == mid
    end = {"bce": 1.0, "partition": 1.0, "overlap": 0.5, "coverage": 0.5, "direction": 1.0}
    assert s.weights(4) == end and s.weights(50) == end and s.final() == end
    c = LossSchedule.from_config({"bce": [1.0, 0.5], "partition": 2, "warmup_epochs": 2})
    assert c.weights(1)["bce"] == pytest.approx(0.75) and c.weights(0)["partition"] == 2.0
    assert LossSchedule(warmup_epochs=0).weights(0) == end
    with pytest.raises(ConfigError, match="unknown keys"):
        LossSchedule.from_config({"partiton": [0, 1]})
    with pytest.raises(ConfigError, match=">= 0"):
        LossSchedule.from_config({"overlap": [0, -1]})


# --- ROI crop and paste ---------------------------------------------------------------------


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


@pytest.mark.parametrize(
    "centre, axes, angle",
    [((320, 170), (30, 18), 20), ((8, 350), (40, 25), -35), ((320, 180), (170, 110), 70)],
)
def test_roi_crop_paste_round_trip(centre, axes, angle):
    mask = np.zeros((360, 640), np.uint8)
    cv2.ellipse(mask, centre, axes, angle, 0, 360, 1, -1)
    mask = mask > 0
    box = roi_box(mask, 0.15)
    x0, y0, x1, y1 = box
    assert x1 - x0 == y1 - y0
    ys, xs = np.nonzero(mask)
    assert x0 <= xs.min() and xs.max() < x1 and y0 <= ys.min() and ys.max() < y1
    roi = crop_resize(mask, box, 128, MASK_INTERP)
    assert roi.shape == (128, 128) and roi.dtype == bool
    back = paste_back(roi, box, mask.shape)
    assert back.shape == mask.shape and iou(back, mask) > 0.97
    rgb = np.dstack([mask.astype(np.uint8) * 255] * 3)
    assert crop_resize(rgb, box, 96).shape == (96, 96, 3)


@pytest.mark.parametrize(
    "centre, axes, angle",
    [((320, 170), (30, 12), 20), ((60, 320), (40, 16), -35), ((320, 180), (60, 25), 110)],
)
def test_principal_roi_lays_the_car_lengthwise_and_pastes_back(centre, axes, angle):
    mask = np.zeros((360, 640), np.uint8)
    cv2.ellipse(mask, centre, axes, angle, 0, 360, 1, -1)
    mask = mask > 0
    roi = principal_roi(mask, 96, 0.15)
    crop = warp_roi(mask, roi, 96, MASK_INTERP)
    assert crop.shape == (96, 96) and crop.dtype == bool
    ys, xs = np.nonzero(crop)
    assert np.ptp(xs) > 2 * np.ptp(ys)  # the long axis is horizontal
    assert abs(xs.mean() - 47.5) < 2 and abs(ys.mean() - 47.5) < 2
    assert 0 < xs.min() and xs.max() < 95  # the margin keeps the whole car inside
    back = unwarp_roi(crop.astype(np.uint8), roi, mask.shape, MASK_INTERP) > 0
    assert iou(back, mask) > 0.95
    # float logits go back with the fill outside the ROI
    lg = unwarp_roi(np.ones((96, 96, 2), np.float32), roi, mask.shape, fill=-5.0)
    assert lg.shape == (360, 640, 2) and (lg[mask] == 1).all() and lg.min() == -5.0


def test_principal_roi_input_keeps_parts_on_their_pixels():
    rgb, mask, parts = synthetic_frame(np.random.default_rng(3), 90, 120)
    x, m, p, roi = prepare_input(rgb, mask, "roi", roi_size=48, parts=parts, roi_align="principal")
    assert x.shape == (48, 48, 3) and m.shape == (48, 48) and roi.shape == (2, 3)
    assert ((p > 0) == m).mean() > 0.97
    back = unwarp_roi(p, roi, mask.shape, MASK_INTERP)
    for part in (PART_FRONT, PART_BACK):
        assert iou(back == part, parts == part) > 0.85
    with pytest.raises(ConfigError, match="roi_align"):
        SplitterDataset([], input_mode="roi", roi_align="diagonal")


# --- data -----------------------------------------------------------------------------------


def test_dataset_reads_runs_by_split_and_skips_empty_masks(root):
    train = SplitterDataset(root, "train")
    assert len(train) == 9  # 10 frames, one without a car
    val = SplitterDataset(root, "val")
    assert len(val) == 4 and all(f.parts.parent.parent.name == "val_0000" for f in val.frames)
    s = train[0]
    assert s["image"].shape == (3, H, W) and s["mask"].shape == (1, H, W)
    assert s["target"].shape == (2, H, W)
    assert 0.0 <= s["image"].min() and s["image"].max() <= 1.0
    assert torch.equal(s["target"].sum(0), s["mask"][0])  # front + back = mask
    run = SplitterDataset(root / "runs" / "val_0000", "train")  # a run named directly: any split
    assert len(run) == 4
    roi = SplitterDataset(root, "val", input_mode="roi", roi_size=32)
    for i in range(len(roi)):
        assert roi[i]["mask"].mean() > 0.2  # the car fills the crop
    augmented = SplitterDataset(root, "val", input_mode="roi", roi_size=32, augment=True)
    for i in range(3 * len(augmented)):
        r = augmented[i % len(augmented)]
        assert r["image"].shape == (3, 32, 32) and r["target"].shape == (2, 32, 32)
        assert torch.equal(r["target"].sum(0), r["mask"][0])  # still a partition of the mask
        assert r["mask"].mean() > 0.1
    resized = SplitterDataset(root, "val", full_size=(24, 40))
    assert resized[0]["image"].shape == (3, 24, 40)


def test_dataset_errors_name_the_folder(tmp_path, root):
    with pytest.raises(DataError, match="does not exist"):
        SplitterDataset(tmp_path / "nowhere")
    bare = write_run(tmp_path / "unlabelled", "train", 2, seed=4, with_parts=False)
    with pytest.raises(DataError, match="unlabelled has no parts/"):
        SplitterDataset(bare)
    with pytest.raises(ConfigError, match="input_mode"):
        SplitterDataset(root, input_mode="crop")
    dm = SplitterDataModule(train_sources=[str(root)], val_sources=[str(tmp_path / "none")])
    with pytest.raises(DataError, match="none does not exist"):
        dm.setup("fit")


# --- training and inference -----------------------------------------------------------------


def mean_loss(module: SplitterModule, loader) -> float:
    module.eval()
    with torch.no_grad():
        losses = [
            module.loss_fn(
                module(b["image"], b["mask"]), b["target"], b["mask"], module.schedule.final()
            )["loss"].item()
            for b in loader
        ]
    module.train()
    return float(np.mean(losses))


@pytest.fixture(scope="module")
def trained(root, tmp_path_factory):
    L.seed_everything(0, verbose=False)
    dm = SplitterDataModule(
        train_sources=[str(root)], input_mode="roi", roi_size=32, batch_size=4, augment=False
    )
    module = SplitterModule(
        lr=3e-3,
        schedule={"warmup_epochs": 2},
        dropout=0.0,
        input_mode="roi",
        roi_size=32,
    )
    dm.setup("fit")
    with one_thread():
        return _fit(module, dm, tmp_path_factory)


def _fit(module: SplitterModule, dm: SplitterDataModule, tmp_path_factory) -> dict:
    before = mean_loss(module, dm.train_dataloader())
    trainer = L.Trainer(
        accelerator="cpu",
        max_epochs=10,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
    )
    trainer.fit(module, datamodule=dm)
    after = mean_loss(module, dm.train_dataloader())
    ckpt = tmp_path_factory.mktemp("ckpt") / "splitter.ckpt"
    trainer.save_checkpoint(ckpt)
    return {"before": before, "after": after, "trainer": trainer, "ckpt": ckpt}


@pytest.mark.slow
def test_training_lowers_the_loss_and_logs_metrics(trained):
    assert trained["after"] < 0.5 * trained["before"], (trained["before"], trained["after"])
    logged = trained["trainer"].callback_metrics
    for key in ("train/loss", "train/partition", "val/loss", "val/iou_parts", "val/iou_front"):
        assert key in logged, key
    assert 0.0 <= float(logged["val/partition_error"]) <= 1.0
    assert float(logged["val/iou_parts"]) > 0.5


@pytest.mark.slow
@pytest.mark.parametrize("mode", [None, "full"])
def test_predictor_partitions_the_mask(trained, mode):
    pred = SplitterPredictor(trained["ckpt"], mode=mode)
    assert pred.mode == (mode or "roi") and pred.roi_size == 32
    assert not pred.module.training
    rgb, mask, parts = synthetic_frame(np.random.default_rng(7), 60, 90)
    out = pred.predict(rgb, mask)
    assert out.dtype == np.uint8 and out.shape == mask.shape
    assert set(np.unique(out)) <= {0, 1, 2}
    assert np.array_equal(out > 0, mask)  # every mask pixel front or back, nothing outside
    assert not pred.predict(rgb, np.zeros_like(mask)).any()
    if mode is None:  # the mode it was trained in: mostly right
        correct = (out == parts)[mask].mean()
        assert correct > 0.7, correct


def test_a_global_context_checkpoint_loads_with_its_context(tmp_path):
    module = SplitterModule(input_mode="roi", roi_size=32, context="global")
    ckpt = tmp_path / "ctx.ckpt"
    torch.save(
        {
            "state_dict": module.state_dict(),
            "hyper_parameters": dict(module.hparams),
            "pytorch-lightning_version": L.__version__,
        },
        ckpt,
    )
    pred = SplitterPredictor(ckpt)
    assert pred.module.net.context == "global"
    rgb, mask, _ = synthetic_frame(np.random.default_rng(3), 60, 90)
    out = pred.predict(rgb, mask)
    assert np.array_equal(out > 0, mask)


def test_predictor_errors_say_how_to_get_a_checkpoint(tmp_path):
    with pytest.raises(DataError, match="nser.train experiment=splitter_sim"):
        SplitterPredictor(tmp_path / "missing.ckpt")
    junk = tmp_path / "junk.ckpt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(DataError, match="not a mask splitter"):
        SplitterPredictor(junk)
    other = tmp_path / "other.ckpt"
    torch.save({"state_dict": {"w": torch.zeros(1)}}, other)
    with pytest.raises(DataError, match="not a mask splitter"):
        SplitterPredictor(other)


@pytest.mark.slow
def test_learned_perception_with_the_true_mask_runs_the_splitter_alone(trained):
    from nser.core.errors import DataError
    from nser.geometry.camera import Intrinsics
    from nser.perception.base import Observation
    from nser.perception.learned import LearnedPerception

    intr = Intrinsics(width=90, height=60, f=80.0, cx=45.0, cy=30.0)
    cfg = {"mask_source": "truth", "splitter_checkpoint": str(trained["ckpt"]), "min_car_pixels": 4}
    perception = LearnedPerception.from_config(cfg, intr)  # no yolo_weights needed
    assert perception.segmenter is None
    rgb, mask, parts = synthetic_frame(np.random.default_rng(5), 60, 90)
    res = perception(Observation(t=0.0, rgb=rgb, part=parts))
    assert res.keypoints is not None and res.confidence == 1.0
    assert np.array_equal(res.part > 0, mask)  # the splitter split the twin's own mask
    with pytest.raises(DataError, match="mask_source=yolo"):
        perception(Observation(t=0.0, rgb=rgb))
    with pytest.raises(ConfigError, match="perception.mask_source"):
        LearnedPerception.from_config({**cfg, "mask_source": "sam"}, intr)
