"""A mask splitter told the car's heading (``model.context=told``): the nose's image direction
from the camera and the car's heading, how the data carry it through crops and augmentation, the
network's use of it, and the refusals and the hover where it is missing.

The synthetic runs are seen straight down, so a car's image direction follows from its heading
in closed form; their cars are one colour, so only the told direction names the front.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import lightning as L
import numpy as np
import pandas as pd
import pytest
import torch

from nser.core.errors import ConfigError, DataError
from nser.data.splitter_data import (
    NoseView,
    SplitterDataModule,
    SplitterDataset,
    input_direction,
    prepare_input,
)
from nser.geometry.camera import Intrinsics, camera_rotation
from nser.geometry.heading import image_heading
from nser.geometry.obb import PART_BACK, PART_FRONT
from nser.models.splitter import MaskSplitter, SplitterModule
from nser.perception.splitter import SplitterPredictor

H, W = 48, 64
INTR = Intrinsics(W, H, 50.0, W / 2.0, H / 2.0)
DOWN = math.pi / 2  # the gimbal straight down: image x = world -y, image y = world -x at yaw 0


def heading_for(angle: float) -> float:
    """The car heading (rad) whose nose points along image angle ``angle`` seen straight down
    from yaw 0."""
    return math.atan2(-math.cos(angle), -math.sin(angle))


def one_colour_frame(rng: np.random.Generator):
    """RGB, mask, parts and the image angle of a one-coloured rotated car: the front is the
    half towards the angle, which nothing in the image shows."""
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    cx, cy = rng.uniform(0.4, 0.6) * W, rng.uniform(0.4, 0.6) * H
    a = rng.uniform(-math.pi, math.pi)
    u = (xx - cx) * math.cos(a) + (yy - cy) * math.sin(a)
    v = -(xx - cx) * math.sin(a) + (yy - cy) * math.cos(a)
    mask = (np.abs(u) <= 0.22 * H) & (np.abs(v) <= 0.12 * H)
    parts = np.where(mask, np.where(u >= 0, PART_FRONT, PART_BACK), 0).astype(np.uint8)
    rgb = rng.integers(90, 150, size=(H, W, 3)).astype(np.uint8)
    rgb[mask] = (180, 60, 60)
    return rgb, mask, parts, a


def write_told_run(run: Path, split: str, n: int, seed: int, table: bool = True) -> Path:
    rng = np.random.default_rng(seed)
    for sub in ("images", "masks", "parts"):
        (run / sub).mkdir(parents=True, exist_ok=True)
    rows = []
    for i in range(n):
        rgb, mask, parts, a = one_colour_frame(rng)
        name = f"{i:06d}"
        cv2.imwrite(str(run / "images" / f"{name}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(run / "masks" / f"{name}.png"), mask.astype(np.uint8) * 255)
        cv2.imwrite(str(run / "parts" / f"{name}.png"), parts)
        rows.append({"frame": i, "drone_yaw": 0.0, "gimbal_deg": 90.0, "car_yaw": heading_for(a)})
    if table:
        pd.DataFrame(rows).to_csv(run / "frames.csv", index=False)
    meta = {"complete": True, "split": split, "n_frames": n, "image_format": "png"}
    meta["intrinsics"] = INTR.to_dict()
    (run / "meta.json").write_text(json.dumps(meta))
    return run


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("told") / "ds"
    for k in range(4):
        write_told_run(base / "runs" / f"train_{k:04d}", "train", 8, seed=10 + k)
    write_told_run(base / "runs" / "val_0000", "val", 6, seed=3)
    return base


def centroid_direction(target: torch.Tensor) -> np.ndarray:
    """Unit vector from the back part's centroid to the front's, of a 2×H×W target."""
    h, w = target.shape[-2:]
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    t = target.numpy()
    c = [np.array([(xx * m).sum(), (yy * m).sum()]) / m.sum() for m in t]
    d = c[0] - c[1]
    return d / np.linalg.norm(d)


# --- geometry -------------------------------------------------------------------------------


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.0])
@pytest.mark.parametrize("heading", [0.0, 1.2, -2.5, math.pi])
def test_image_heading_points_from_the_projected_tail_to_the_projected_nose(yaw, heading):
    """A car's footprint on the ground, projected: its nose half's centroid lies along
    image_heading from its tail half's, at a tilted gimbal."""
    intr = Intrinsics.from_hfov(640, 360, 69.0)
    pitch = math.radians(50.0)
    rot = camera_rotation(yaw, pitch)
    forward = np.array([math.cos(yaw), math.sin(yaw)])
    centre = 1.3 * forward  # on the ground 1.3 m ahead of the point below the camera (1 m up)
    nose = np.array([math.cos(heading), math.sin(heading)])
    side = np.array([-nose[1], nose[0]])

    def pixels(along: np.ndarray) -> np.ndarray:
        pts = [centre + a * 0.2 * nose + s * 0.08 * side for a in along for s in (-1, 0, 1)]
        world = np.array([[p[0], p[1], -1.0] for p in pts])  # camera at the origin, 1 m up
        return intr.project(world @ rot)

    front, back = pixels(np.linspace(0.05, 1, 8)), pixels(np.linspace(-1, -0.05, 8))
    want = front.mean(0) - back.mean(0)
    mid = pixels(np.array([0.0])).mean(0)
    got = image_heading(mid, intr, yaw, pitch, heading)
    assert got is not None and np.isclose(np.linalg.norm(got), 1.0)
    assert got @ (want / np.linalg.norm(want)) > 0.99


def test_image_heading_is_none_above_the_horizon():
    intr = Intrinsics.from_hfov(640, 360, 69.0)
    assert image_heading([320, 0], intr, 0.0, math.radians(5.0), 0.0) is None


def test_nose_view_seen_straight_down_matches_the_closed_form():
    rng = np.random.default_rng(0)
    for _ in range(5):
        _, mask, parts, a = one_colour_frame(rng)
        d = NoseView(INTR, 0.0, DOWN, heading_for(a)).direction(mask)
        assert d @ np.array([math.cos(a), math.sin(a)]) > 0.999
    assert NoseView(INTR, 0.0, DOWN, 0.0).direction(np.zeros((H, W), bool)) is None


def test_input_direction_follows_each_kind_of_roi():
    d = np.array([0.6, 0.8])
    assert np.allclose(input_direction(d, (0, 0, 10, 10), (H, W), (32, 32)), d)
    rgb, mask, parts, a = one_colour_frame(np.random.default_rng(1))
    _, _, roi_parts, roi = prepare_input(
        rgb, mask, "roi", roi_size=32, parts=parts, roi_align="principal"
    )
    nose = np.array([math.cos(a), math.sin(a)])
    got = input_direction(nose, roi, (H, W), (32, 32))
    target = torch.from_numpy(np.stack([roi_parts == PART_FRONT, roi_parts == PART_BACK]) * 1.0)
    assert got @ centroid_direction(target) > 0.97
    # a whole frame squeezed to half its width: x shrinks against y
    got = input_direction(np.array([1.0, 1.0]), None, (H, W), (H, W // 2))
    assert np.allclose(got, np.array([0.5, 1.0]) / math.hypot(0.5, 1.0))


# --- data -----------------------------------------------------------------------------------


@pytest.mark.parametrize("align", ["box", "principal"])
@pytest.mark.parametrize("augment", [False, True])
def test_the_told_direction_points_at_the_true_front_through_crops_and_augmentation(
    root, align, augment
):
    ds = SplitterDataset(
        root, "train", "roi", roi_size=32, augment=augment, roi_align=align, told=True
    )
    assert len(ds) == 32
    torch.manual_seed(0)
    np.random.seed(0)
    cos = []
    for i in range(len(ds)):
        item = ds[i]
        assert item["direction"].shape == (2,)
        if item["target"][0].sum() > 3 and item["target"][1].sum() > 3:
            cos.append(float(item["direction"].numpy() @ centroid_direction(item["target"])))
    assert len(cos) > 20 and min(cos) > 0.9, sorted(cos)[:3]
    assert "direction" not in SplitterDataset(root, "train", "roi", roi_size=32)[0]


def test_told_data_without_the_pose_columns_are_refused_by_name(tmp_path):
    run = write_told_run(tmp_path / "runs" / "train_0000", "train", 2, seed=0, table=False)
    pd.DataFrame({"frame": [0, 1], "drone_yaw": [0.0, 0.0]}).to_csv(run / "frames.csv")
    with pytest.raises(DataError, match=r"(?s)train_0000.*gimbal_deg.*car_yaw.*context=none"):
        SplitterDataset(tmp_path, "train", "roi", roi_size=32, told=True)
    meta = json.loads((run / "meta.json").read_text())
    del meta["intrinsics"]
    (run / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DataError, match=r"meta.json has no 'intrinsics'"):
        SplitterDataset(tmp_path, "train", "roi", roi_size=32, told=True)
    assert len(SplitterDataset(tmp_path, "train", "roi", roi_size=32)) == 2  # untold: fine


# --- network and inference ------------------------------------------------------------------


def test_a_told_net_needs_the_direction_and_uses_it():
    net = MaskSplitter(context="told").eval()
    x = torch.rand(2, 4, 32, 40)
    with pytest.raises(ValueError, match="model.context=told"):
        net(x)
    with torch.no_grad():
        a = net(x, torch.tensor([[1.0, 0.0], [0.0, 1.0]]))
        b = net(x, torch.tensor([[-1.0, 0.0], [0.0, -1.0]]))
    assert a.shape == (2, 2, 32, 40)
    assert not torch.allclose(a, b)  # the direction reaches the logits


def save(module: SplitterModule, path: Path) -> Path:
    hp = dict(module.hparams)
    ckpt = {"state_dict": module.state_dict(), "hyper_parameters": hp}
    torch.save({**ckpt, "pytorch-lightning_version": L.__version__}, path)
    return path


def test_a_told_predictor_needs_the_direction_and_refuses_the_exported_runtimes(tmp_path):
    module = SplitterModule(input_mode="roi", roi_size=32, context="told")
    pred = SplitterPredictor(save(module, tmp_path / "t.ckpt"))
    assert pred.told
    rgb, mask, _, a = one_colour_frame(np.random.default_rng(2))
    with pytest.raises(ValueError, match="NoseView.direction"):
        pred.predict(rgb, mask)
    out = pred.predict(rgb, mask, np.array([math.cos(a), math.sin(a)]))
    assert np.array_equal(out > 0, mask)
    with pytest.raises(ConfigError, match="perception.runtime=torch"):
        pred.set_runtime("onnx", "fp32")


def test_learned_perception_with_a_told_splitter_hovers_without_a_yaw(tmp_path):
    from nser.perception.base import Observation
    from nser.perception.learned import LearnedPerception

    ckpt = save(SplitterModule(input_mode="roi", roi_size=32, context="told"), tmp_path / "t.ckpt")
    cfg = {"mask_source": "truth", "splitter_checkpoint": str(ckpt), "min_car_pixels": 4}
    perception = LearnedPerception.from_config(cfg, INTR)
    perception.set_gimbal(90.0)
    assert perception.told
    rgb, mask, parts, a = one_colour_frame(np.random.default_rng(4))
    twin = {"car_heading": heading_for(a)}
    assert perception(Observation(0.0, rgb, parts, {"yaw": 0.0}, twin)).found
    assert not perception(Observation(0.0, rgb, parts, None, twin)).found  # no yaw: hover
    assert not perception(Observation(0.0, rgb, parts, {"yaw": 0.0})).found  # no heading
    perception.set_heading(heading_for(a))  # goal.heading_deg on a real drone
    assert perception(Observation(0.0, rgb, parts, {"yaw": 0.0})).found


def test_a_real_flight_with_a_told_splitter_needs_goal_heading_deg():
    from types import SimpleNamespace

    from nser.flight.session import _told_nose

    told = SimpleNamespace(told=True)
    with pytest.raises(ConfigError, match="goal.heading_deg"):
        _told_nose(told, {}, real=True)
    assert _told_nose(told, {}, real=False) is None  # the twin's frames carry their car
    assert _told_nose(told, {"heading_deg": 90.0}, real=True) == pytest.approx(-math.pi / 2)
    assert _told_nose(SimpleNamespace(), {}, real=True) is None


@pytest.mark.slow
def test_only_the_told_splitter_learns_a_front_the_image_does_not_show(root, one_torch_thread):
    """One-coloured cars: the told net learns the split, the paper's net cannot beat a coin."""
    scores = {}
    for context in ("told", "none"):
        L.seed_everything(0, verbose=False)
        dm = SplitterDataModule(
            [str(root)],
            input_mode="roi",
            roi_size=32,
            batch_size=8,
            augment=False,
            told=context == "told",
        )
        module = SplitterModule(
            lr=3e-3,
            schedule={"warmup_epochs": 2},
            dropout=0.0,
            input_mode="roi",
            roi_size=32,
            context=context,
        )
        trainer = L.Trainer(
            accelerator="cpu",
            max_epochs=12,
            logger=False,
            enable_checkpointing=False,
            enable_progress_bar=False,
            enable_model_summary=False,
            num_sanity_val_steps=0,
        )
        trainer.fit(module, datamodule=dm)
        scores[context] = float(trainer.callback_metrics["val/iou_parts"])
    assert scores["told"] > 0.75 and scores["none"] < 0.6, scores


def test_perceval_tells_a_told_splitter_each_frame_nose(root):
    """Run frames' views carry the car's heading; the evaluation's predictor passes the nose
    on, and without one a told splitter does not run (no parts, scored as a miss)."""
    from types import SimpleNamespace

    from nser.data.ground_truth import run_views
    from nser.perception.evaluation import SegmenterPredictor

    run = root / "runs" / "val_0000"
    views = run_views(run, json.loads((run / "meta.json").read_text()))
    rgb, mask, parts, a = one_colour_frame(np.random.default_rng(3))  # val_0000's first frame
    nose = views["000000"].nose()
    assert nose.direction(mask) @ np.array([math.cos(a), math.sin(a)]) > 0.999

    class Told:
        told, given = True, []

        def predict(self, rgb, mask, direction):
            self.given.append(direction)
            return parts

    sp = SegmenterPredictor(lambda rgb: SimpleNamespace(mask=mask, confidence=0.9), Told(), 4)
    assert sp(rgb).part is None
    assert sp(rgb, nose=nose).part is parts
    assert Told.given[0] @ np.array([math.cos(a), math.sin(a)]) > 0.999
