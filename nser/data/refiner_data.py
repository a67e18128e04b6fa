"""Training data of the mask refiner (:mod:`nser.models.refiner`): ROI crops of twin frames,
each with a segmenter-like degraded copy of its true car mask beside the truth.

The degradation (:func:`degrade_mask`, pure numpy / OpenCV) draws what a YOLO-seg mask does to a
car: the floor between the wheels bridged (a morphological close), thin parts cut off (an
open), the outline grown or shrunk by a pixel or two, and the whole mask rebuilt from a coarse
grid (YOLO's prototypes live at ¼ of its input) at a random phase, the darkest floor next to
the car (its shadow, the floor seen under it) taken in, then made soft again like a
sigmoid of YOLO's logits. Degrading the truth, instead of running one YOLO over its own training
frames, keeps the refiner independent of any one segmenter and of how well that one fits its
training set.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from nser.core.errors import ConfigError
from nser.data.splitter_data import (
    MASK_INTERP,
    SplitterDataModule,
    crop_resize,
    image_interpolation,
    index_frames,
    load_frame,
    resolve_runs,
    roi_box,
)


@dataclass(frozen=True)
class Degradation:
    """Ranges of :func:`degrade_mask` (``model.degrade``); pixels are the frame's.

    ``stride``: the coarse grid's cell, drawn in [stride/1.5, stride·1.5] (4: YOLO at imgsz 640
    on a 640-wide frame); ``close_px`` / ``open_px``: the largest radius of the close / open,
    each applied with probability ``p_close`` / ``p_open``; ``shadow_px``: the farthest the
    mask reaches into the dark floor round the car (its shadow, the floor seen under it), with
    probability ``p_shadow``; ``grow_px``: the outline moved by up
    to this many pixels either way; ``shift_px``: the grid's offset; ``sharpness``: the
    [low, high] slope of the final sigmoid (per unit of coverage)."""

    stride: float = 4.0
    close_px: int = 8
    p_close: float = 0.8
    open_px: int = 2
    p_open: float = 0.3
    shadow_px: int = 6
    p_shadow: float = 0.5
    grow_px: float = 2.5
    shift_px: float = 1.5
    sharpness: tuple[float, float] = (6.0, 16.0)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any] | Degradation | None) -> Degradation:
        if cfg is None:
            return cls()
        if isinstance(cfg, Degradation):
            return cfg
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(cfg) - known)
        if unknown:
            raise ConfigError(
                f"model.degrade has unknown keys {unknown}; allowed: {sorted(known)}."
            )
        kw: dict[str, Any] = dict(cfg)
        if "sharpness" in kw:
            pair = tuple(float(v) for v in kw["sharpness"])
            if len(pair) != 2 or not 0 < pair[0] <= pair[1]:
                raise ConfigError(
                    f"model.degrade.sharpness={kw['sharpness']!r} must be [low, high], 0 < low <= high."
                )
            kw["sharpness"] = pair
        for key in ("p_close", "p_open", "p_shadow"):
            if key in kw and not 0.0 <= float(kw[key]) <= 1.0:
                raise ConfigError(
                    f"model.degrade.{key}={kw[key]!r} must be a probability in [0, 1]."
                )
        for key in ("stride", "close_px", "open_px", "shadow_px", "grow_px", "shift_px"):
            if key in kw and not float(kw[key]) >= 0:
                raise ConfigError(f"model.degrade.{key}={kw[key]!r} must be >= 0.")
        if "stride" in kw and float(kw["stride"]) < 1:
            raise ConfigError(f"model.degrade.stride={kw['stride']!r} must be >= 1 pixel.")
        return cls(**kw)


def _disk(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def degrade_mask(
    mask: np.ndarray,
    rng: np.random.Generator,
    d: Degradation = Degradation(),
    rgb: np.ndarray | None = None,
) -> np.ndarray:
    """A segmenter-like soft copy (float32 H×W in [0, 1]) of the binary ``mask`` (H×W);
    with the frame (``rgb``), the mask may also take the darkest floor next to the car."""
    m = (np.asarray(mask) > 0).astype(np.uint8)
    if rgb is not None and d.shadow_px >= 1 and rng.random() < d.p_shadow:
        ring = cv2.dilate(m, _disk(int(rng.integers(1, d.shadow_px + 1)))).astype(bool) & (m == 0)
        if ring.any():
            lum = np.asarray(rgb, np.float32).mean(axis=-1)
            dark = ring & (lum <= np.quantile(lum[ring], rng.uniform(0.2, 0.6)))
            m = cv2.morphologyEx(m | dark.astype(np.uint8), cv2.MORPH_CLOSE, _disk(1))
    if d.close_px >= 1 and rng.random() < d.p_close:
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, _disk(int(rng.integers(1, d.close_px + 1))))
    if d.open_px >= 1 and rng.random() < d.p_open:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _disk(int(rng.integers(1, d.open_px + 1))))
    grow = int(round(rng.uniform(-d.grow_px, d.grow_px)))
    if grow:
        m = (cv2.dilate if grow > 0 else cv2.erode)(m, _disk(abs(grow)))
    h, w = m.shape
    s = float(d.stride) * math.exp(rng.uniform(-math.log(1.5), math.log(1.5)))
    dx, dy = rng.uniform(-d.shift_px, d.shift_px, size=2)
    # sample the mask's coverage on a coarse grid (cell s, offset dx, dy), then back to pixels
    gw, gh = max(1, math.ceil(w / s) + 1), max(1, math.ceil(h / s) + 1)
    down = np.array([[1 / s, 0, -dx / s], [0, 1 / s, -dy / s]], np.float64)
    blurred = (
        cv2.GaussianBlur(m.astype(np.float32), (0, 0), 0.5 * s) if s > 1.5 else m.astype(np.float32)
    )
    coarse = cv2.warpAffine(blurred, down, (gw, gh), flags=cv2.INTER_LINEAR)
    up = cv2.warpAffine(coarse, down, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    k = rng.uniform(*d.sharpness)
    return (1.0 / (1.0 + np.exp(-k * (up - 0.5)))).astype(np.float32)


def refiner_crop(
    rgb: np.ndarray, prob: np.ndarray, roi_size: int, roi_margin: float
) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int, int]] | None:
    """The (RGB, probability) ROI crops at roi_size² around where ``prob`` > ½ and the box, as
    training and inference both cut them; None where the probability is nowhere above ½."""
    seen = prob > 0.5
    if not seen.any():
        return None
    box = roi_box(seen, roi_margin)
    interp = image_interpolation(box[2] - box[0], roi_size)
    return (
        crop_resize(rgb, box, roi_size, interp),
        crop_resize(prob.astype(np.float32), box, roi_size, cv2.INTER_LINEAR),
        box,
    )


def build_refiner_augmentation() -> Any:
    """Exact geometric moves (flips, quarter turns: the soft input follows pixel for pixel) and
    photometric changes of the frame alone. A mask has no front, so any flip is fair, and hue
    may turn fully round: the refiner must not learn the training cars' colours."""
    from nser._offline import ensure_offline

    ensure_offline()
    import albumentations as A

    return A.Compose(
        [
            A.HorizontalFlip(p=0.5),
            A.VerticalFlip(p=0.5),
            A.RandomRotate90(p=0.5),
            A.RandomBrightnessContrast(brightness_limit=0.3, contrast_limit=0.3, p=0.6),
            A.HueSaturationValue(
                hue_shift_limit=180, sat_shift_limit=40, val_shift_limit=20, p=0.6
            ),
            A.OneOf(
                [A.GaussianBlur(blur_limit=(3, 5), p=1.0), A.MotionBlur(blur_limit=(3, 7), p=1.0)],
                p=0.2,
            ),
            A.GaussNoise(std_range=(0.01, 0.05), p=0.3),
        ],
        additional_targets={"prob": "mask"},
    )


class RefinerDataset(Dataset):
    """Samples ``{"image": 3×S×S in [0, 1], "prob": 1×S×S, "target": 1×S×S}``. Training draws a
    new degradation each time a frame is seen; validation's is fixed by the frame's index."""

    def __init__(
        self,
        sources: str | Path | Sequence[str | Path],
        split: str | None = "train",
        roi_size: int = 96,
        roi_margin: float = 0.15,
        augment: bool = False,
        min_mask_pixels: int = 20,
        degrade: Mapping[str, Any] | None = None,
    ) -> None:
        if int(roi_size) < 16:
            raise ConfigError(f"model.roi_size={roi_size!r} must be at least 16 pixels.")
        self.roi_size, self.roi_margin = int(roi_size), float(roi_margin)
        self.degrade = Degradation.from_config(degrade)
        self.split = split
        self.runs = resolve_runs(sources, split)
        self.frames = index_frames(self.runs, max(int(min_mask_pixels), 1))
        self.augment = build_refiner_augmentation() if augment else None

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        rgb, mask, _ = load_frame(self.frames[i])
        rng = np.random.default_rng(i if self.augment is None else None)
        prob = degrade_mask(mask, rng, self.degrade, rgb)
        cut = refiner_crop(rgb, prob, self.roi_size, self.roi_margin)
        if cut is None:  # degraded to nothing (a tiny car eroded): the truth as the input
            prob = mask.astype(np.float32)
            cut = refiner_crop(rgb, prob, self.roi_size, self.roi_margin)
        image, p, box = cut
        target = crop_resize(mask, box, self.roi_size, MASK_INTERP).astype(np.uint8)
        if self.augment is not None:
            out = self.augment(image=image, mask=target, prob=p)
            image, target, p = out["image"], out["mask"], out["prob"]
        return {
            "image": torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))).float()
            / 255.0,
            "prob": torch.from_numpy(np.ascontiguousarray(p, dtype=np.float32))[None],
            "target": torch.from_numpy((np.asarray(target) > 0)[None].astype(np.float32)),
        }


class RefinerDataModule(SplitterDataModule):
    """Train/val refiner data: the splitter's sources and loaders, :class:`RefinerDataset`
    samples (``val_sources`` None: the ``val`` runs of the dataset roots given)."""

    dataset_class = RefinerDataset

    def __init__(
        self,
        train_sources: str | Sequence[str],
        val_sources: str | Sequence[str] | None = None,
        roi_size: int = 96,
        roi_margin: float = 0.15,
        batch_size: int = 16,
        num_workers: int = 0,
        augment: bool = True,
        min_mask_pixels: int = 20,
        degrade: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__(
            train_sources,
            val_sources,
            input_mode="roi",
            roi_size=roi_size,
            roi_margin=roi_margin,
            batch_size=batch_size,
            num_workers=num_workers,
            augment=augment,
            min_mask_pixels=min_mask_pixels,
        )
        Degradation.from_config(degrade)  # a bad range fails here, not in a worker
        self.common = dict(
            roi_size=roi_size,
            roi_margin=roi_margin,
            min_mask_pixels=min_mask_pixels,
            degrade=degrade,
        )
