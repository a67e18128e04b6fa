"""Mask-splitter data: frames, car masks and front/back part maps read from run folders.

Sources are run folders (``RUN/images``, ``RUN/masks``, ``RUN/parts``; see
:mod:`nser.data.runs`) or dataset roots (a folder holding ``runs/``, e.g. a ``nser.generate``
output, or a folder of run folders). Annotated real frames use the same run format, so twin and
real data mix freely. From a root only the runs whose ``meta.json`` ``split`` matches are taken;
a run folder named on its own is taken whatever its split.

Only frames with a part map are samples (annotated real runs may label a subset of frames), and
frames whose car mask has fewer than ``min_mask_pixels`` pixels are skipped: with no car there is
nothing to split and the teacher never calls the splitter.

Two input modes: ``full`` feeds the whole frame (optionally resized to ``full_size`` = (H, W));
``roi`` crops a square around the car mask's bounding box with a margin and resizes it to
``roi_size``: far cheaper on a CPU at the same car resolution. The ROI is either aligned with the
frame (``roi_align=box``) or turned so that the mask's principal axis, the car's length, lies
horizontal (``roi_align=principal``): the network then sees every car lengthwise and has only to
tell its left end from its right, instead of learning each cue at every rotation. The crop /
paste functions here are pure so that inference (:mod:`nser.perception.splitter`) uses the very
same.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import lightning as L
import numpy as np
import pandas as pd
import torch
from torch.utils.data import DataLoader, Dataset

from nser.core.errors import ConfigError, DataError, check_choice
from nser.core.io import read_json
from nser.geometry.camera import Intrinsics
from nser.geometry.heading import image_heading
from nser.geometry.obb import PART_BACK, PART_FRONT, mask_centroid

INPUT_MODES = ("full", "roi")
ROI_ALIGNS = ("box", "principal")
Box = tuple[int, int, int, int]
# Nearest-neighbour resize for masks and part maps. OpenCV's INTER_NEAREST samples pixel corners
# (a half-pixel shift: a crop→paste round trip of a small car loses ≈ 7 % IoU); _EXACT samples
# pixel centres (round trip IoU ≈ 1).
MASK_INTERP = cv2.INTER_NEAREST_EXACT

# ---------------------------------------------------------------------------------------------
# ROI crop and paste (pure, shared with inference)
# ---------------------------------------------------------------------------------------------


def roi_box(mask: np.ndarray, margin: float = 0.15, min_side: int = 8) -> Box:
    """Square box (x0, y0, x1, y1), x1/y1 exclusive, centred on the mask's bounding box.

    Side = the longer bounding-box side · (1 + 2·margin), i.e. ``margin`` of it on each side (so a
    slightly different mask, e.g. YOLO's instead of the ground truth, gives nearly the same
    crop). Square keeps the car's aspect ratio through the resize. The box may reach outside the
    frame; :func:`crop_resize` pads with zeros there.
    """
    ys, xs = np.nonzero(np.asarray(mask))
    if xs.size == 0:
        raise ValueError("roi_box needs a non-empty mask")
    x0, x1 = int(xs.min()), int(xs.max()) + 1
    y0, y1 = int(ys.min()), int(ys.max()) + 1
    side = max(int(math.ceil(max(x1 - x0, y1 - y0) * (1.0 + 2.0 * margin))), min_side)
    bx0 = int(math.floor((x0 + x1 - side) / 2.0))
    by0 = int(math.floor((y0 + y1 - side) / 2.0))
    return bx0, by0, bx0 + side, by0 + side


def _resize(arr: np.ndarray, size_wh: tuple[int, int], interpolation: int) -> np.ndarray:
    """cv2.resize that keeps bool/int dtypes and a channel axis of any length."""
    is_bool = arr.dtype.kind == "b"
    a = arr.astype(np.uint8) if is_bool else arr
    out = cv2.resize(a, size_wh, interpolation=interpolation)
    if arr.ndim == 3 and out.ndim == 2:
        out = out[..., None]
    return out.astype(bool) if is_bool else out


def crop_resize(
    arr: np.ndarray, box: Box, size: int, interpolation: int = cv2.INTER_LINEAR, fill: float = 0
) -> np.ndarray:
    """Crop ``box`` out of an H×W(×C) array (``fill`` where it leaves the frame), resize to
    size×size. Use MASK_INTERP for masks and part maps, INTER_LINEAR/AREA for images."""
    x0, y0, x1, y1 = box
    h, w = arr.shape[:2]
    crop = arr[max(y0, 0) : max(min(y1, h), 0), max(x0, 0) : max(min(x1, w), 0)]
    pad = ((max(-y0, 0), y1 - y0 - max(-y0, 0) - crop.shape[0]),)
    pad += ((max(-x0, 0), x1 - x0 - max(-x0, 0) - crop.shape[1]),)
    pad += ((0, 0),) * (arr.ndim - 2)
    if any(p for pair in pad for p in pair):
        crop = np.pad(crop, pad, constant_values=fill)
    return _resize(np.ascontiguousarray(crop), (size, size), interpolation)


def paste_back(
    pred_roi: np.ndarray,
    box: Box,
    frame_shape: Sequence[int],
    interpolation: int = MASK_INTERP,
    fill: float = 0,
) -> np.ndarray:
    """Inverse of :func:`crop_resize`: resize an S×S(×C) prediction to the box and place it in a
    frame of ``frame_shape[:2]`` filled with ``fill`` (the parts of the box outside are dropped)."""
    x0, y0, x1, y1 = box
    h, w = int(frame_shape[0]), int(frame_shape[1])
    up = _resize(pred_roi, (x1 - x0, y1 - y0), interpolation)
    out = np.full((h, w) + pred_roi.shape[2:], fill, dtype=pred_roi.dtype)
    fx0, fy0, fx1, fy1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if fx1 > fx0 and fy1 > fy0:
        out[fy0:fy1, fx0:fx1] = up[fy0 - y0 : fy1 - y0, fx0 - x0 : fx1 - x0]
    return out


def image_interpolation(src_side: int, dst_side: int) -> int:
    """INTER_AREA when shrinking (no aliasing), INTER_LINEAR when enlarging."""
    return cv2.INTER_AREA if dst_side < src_side else cv2.INTER_LINEAR


def principal_roi(
    mask: np.ndarray, size: int, margin: float = 0.15, min_side: int = 8
) -> np.ndarray:
    """The 2×3 affine map from frame pixels to a size×size ROI whose x axis is the mask's
    principal axis (the eigenvector of its pixel covariance with the larger eigenvalue, turned to
    point right: the map is fixed up to that sign, which the network's flip augmentation covers).

    The square's side is the mask's longer extent along those axes · (1 + 2·margin), centred on
    the extent's middle, as :func:`roi_box` does in frame axes.
    """
    ys, xs = np.nonzero(np.asarray(mask))
    if xs.size == 0:
        raise ValueError("principal_roi needs a non-empty mask")
    pts = np.stack([xs, ys], axis=1).astype(np.float64) + 0.5  # pixel centres
    centre = pts.mean(axis=0)
    d = pts - centre
    if xs.size > 1:
        _, vecs = np.linalg.eigh(d.T @ d)
        u = vecs[:, 1]
    else:
        u = np.array([1.0, 0.0])
    if u[0] < 0 or (u[0] == 0 and u[1] < 0):
        u = -u
    v = np.array([-u[1], u[0]])
    a, b = d @ u, d @ v
    mid = centre + u * (a.max() + a.min()) / 2 + v * (b.max() + b.min()) / 2
    side = max((a.max() - a.min() + 1.0), (b.max() - b.min() + 1.0)) * (1.0 + 2.0 * margin)
    side = max(side, float(min_side))
    k = float(size) / side
    rot = np.stack([u, v]) * k  # rows: ROI x and y axes, in ROI pixels per frame pixel
    return np.hstack([rot, (size / 2.0 - rot @ mid)[:, None]])


def warp_roi(
    arr: np.ndarray, roi: np.ndarray, size: int, interpolation: int = cv2.INTER_LINEAR, fill=0
) -> np.ndarray:
    """Sample the size×size ROI of :func:`principal_roi` out of an H×W(×C) array."""
    if interpolation == MASK_INTERP:  # warpAffine knows no _EXACT; it samples pixel centres
        interpolation = cv2.INTER_NEAREST
    is_bool = arr.dtype.kind == "b"
    a = arr.astype(np.uint8) if is_bool else np.ascontiguousarray(arr)
    out = cv2.warpAffine(
        a, roi, (size, size), flags=interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=fill
    )
    if arr.ndim == 3 and out.ndim == 2:
        out = out[..., None]
    return out.astype(bool) if is_bool else out


def unwarp_roi(
    pred_roi: np.ndarray,
    roi: np.ndarray,
    frame_shape: Sequence[int],
    interpolation: int = cv2.INTER_LINEAR,
    fill: float = 0,
) -> np.ndarray:
    """Inverse of :func:`warp_roi`: an S×S(×C) prediction back in a frame of ``frame_shape[:2]``,
    ``fill`` outside the ROI."""
    h, w = int(frame_shape[0]), int(frame_shape[1])
    if interpolation == MASK_INTERP:
        interpolation = cv2.INTER_NEAREST
    src = np.ascontiguousarray(pred_roi)
    chans = src.shape[2] if src.ndim == 3 else 1
    out = cv2.warpAffine(
        src,
        roi,
        (w, h),
        flags=interpolation | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(fill,) * min(chans, 4),
    )
    if src.ndim == 3 and out.ndim == 2:
        out = out[..., None]
    return out


def prepare_input(
    rgb: np.ndarray,
    mask: np.ndarray,
    mode: str,
    *,
    roi_size: int = 128,
    roi_margin: float = 0.15,
    full_size: Sequence[int] | None = None,
    parts: np.ndarray | None = None,
    roi_align: str = "box",
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, Box | np.ndarray | None]:
    """Frame → network-sized (rgb, mask, parts, roi) as training and inference both do it.

    ``roi`` is the ROI box in ``roi`` mode with ``roi_align=box``, the 2×3 frame → ROI affine map
    with ``roi_align=principal``, None in ``full`` mode. ``mask`` must be non-empty in ``roi``
    mode.
    """
    if mode == "roi" and roi_align == "principal":
        roi = principal_roi(mask, roi_size, roi_margin)
        scale = float(np.hypot(*roi[0, :2]))
        # shrinking: warpAffine has no area filter, so pre-blur to the new scale
        sigma = 0.5 * (1.0 / scale - 1.0) if scale < 1.0 else 0.0
        src = cv2.GaussianBlur(rgb, (0, 0), sigma) if sigma > 0.3 else rgb
        rgb = warp_roi(src, roi, roi_size, cv2.INTER_LINEAR)
        mask = warp_roi(mask, roi, roi_size, MASK_INTERP)
        if parts is not None:
            parts = warp_roi(parts, roi, roi_size, MASK_INTERP)
        return rgb, mask, parts, roi
    if mode == "roi":
        box = roi_box(mask, roi_margin)
        interp = image_interpolation(box[2] - box[0], roi_size)
        rgb = crop_resize(rgb, box, roi_size, interp)
        mask = crop_resize(mask, box, roi_size, MASK_INTERP)
        if parts is not None:
            parts = crop_resize(parts, box, roi_size, MASK_INTERP)
        return rgb, mask, parts, box
    if full_size is not None and tuple(rgb.shape[:2]) != tuple(full_size):
        size_wh = (int(full_size[1]), int(full_size[0]))
        rgb = _resize(rgb, size_wh, image_interpolation(rgb.shape[1], size_wh[0]))
        mask = _resize(mask, size_wh, MASK_INTERP)
        if parts is not None:
            parts = _resize(parts, size_wh, MASK_INTERP)
    return rgb, mask, parts, None


@dataclass(frozen=True)
class NoseView:
    """What tells a splitter (``model.context=told``) where the car's nose is on screen: the
    frame's camera, the drone's yaw, the gimbal's tilt below the horizon and the car's nose
    heading on the ground (rad, the yaw's frame)."""

    intr: Intrinsics
    yaw: float
    pitch_down: float
    heading: float

    def direction(self, mask: np.ndarray) -> np.ndarray | None:
        """The unit direction (du, dv) of the car's nose at the mask's centroid, in the frame's
        pixels; ``None`` for an empty mask or a centroid whose ray misses the ground."""
        c = mask_centroid(np.asarray(mask) > 0)
        if c is None:
            return None
        c = self.intr.undistort(np.asarray(c, float).reshape(1, 2))
        return image_heading(c, self.intr, self.yaw, self.pitch_down, self.heading)


def input_direction(
    direction: np.ndarray,
    roi: Box | np.ndarray | None,
    frame_hw: Sequence[int],
    net_hw: Sequence[int],
) -> np.ndarray:
    """A frame-pixel direction as the network's input sees it (:func:`prepare_input`'s ``roi``):
    unchanged in a frame-aligned square crop, turned with a principal-axis ROI, scaled per axis
    where a whole frame is resized."""
    d = np.asarray(direction, np.float64).reshape(2)
    if isinstance(roi, np.ndarray):
        d = roi[:, :2] @ d
    elif roi is None:
        d = d * np.array([net_hw[1] / frame_hw[1], net_hw[0] / frame_hw[0]])
    return _unit(d)


def _unit(d: np.ndarray) -> np.ndarray:
    return (d / max(float(np.hypot(*d)), 1e-12)).astype(np.float32)


# ---------------------------------------------------------------------------------------------
# Sources → frames
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SplitterFrame:
    """Files of one sample; ``mask`` None means the mask is taken as ``parts > 0``."""

    image: Path
    mask: Path | None
    parts: Path
    view: NoseView | None = None  # for a splitter told the heading


def _as_paths(sources: str | Path | Sequence[str | Path] | None) -> list[Path]:
    if sources is None:
        return []
    if isinstance(sources, str | Path):
        return [Path(sources)]
    return [Path(s) for s in sources]


def _is_run(path: Path) -> bool:
    return (path / "images").is_dir()


def resolve_runs(sources: str | Path | Sequence[str | Path], split: str | None) -> list[Path]:
    """Run folders of ``sources`` (runs named directly, or the ``split`` runs of each root)."""
    runs: list[Path] = []
    for src in _as_paths(sources):
        if not src.is_dir():
            raise DataError(
                f"splitter data source {src} does not exist. Generate twin data with "
                "`python -m nser.generate` or point the source at a run folder or dataset root."
            )
        if _is_run(src):
            runs.append(src)
            continue
        parent = src / "runs" if (src / "runs").is_dir() else src
        children = sorted(p for p in parent.iterdir() if p.is_dir() and not p.name.startswith("."))
        children = [p for p in children if _is_run(p)]
        if not children:
            raise DataError(
                f"splitter data source {src} is neither a run folder (with images/) nor a "
                "dataset root (with runs/ holding run folders)."
            )
        for run in children:
            if split is None:
                runs.append(run)
                continue
            meta_path = run / "meta.json"
            if not meta_path.is_file():
                raise DataError(
                    f"run folder {run} (in dataset root {src}) has no meta.json, so its split is "
                    'unknown. Add meta.json with "split": "train" or "val", or name the '
                    "run folder itself as a source."
                )
            if read_json(meta_path).get("split") == split:
                runs.append(run)
    return runs


def _car_pixels(run: Path) -> dict[str, int] | None:
    """Mask pixel counts per frame name from frames.csv (cheap), None when not recorded."""
    path = run / "frames.csv"
    if not path.is_file():
        return None
    try:
        df = pd.read_csv(path, usecols=["frame", "car_pixels"])
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError):
        return None
    return {f"{int(f):06d}": int(c) for f, c in zip(df["frame"], df["car_pixels"], strict=True)}


VIEW_COLUMNS = ("drone_yaw", "gimbal_deg", "car_yaw")


def nose_views(run: Path) -> dict[str, NoseView]:
    """Each frame's :class:`NoseView` from a run's table (``drone_yaw``, ``gimbal_deg``,
    ``car_yaw``) and its ``meta.json`` intrinsics; a run without them is a DataError naming what
    is missing."""
    from nser.data.ground_truth import run_views
    from nser.data.runs import read_table

    meta_path = run / "meta.json"
    meta = read_json(meta_path) if meta_path.is_file() else {}
    if "intrinsics" not in meta:
        raise DataError(
            f"{meta_path} has no 'intrinsics', so a splitter told the heading "
            "(model.context=told) cannot place the car's nose on its frames. Train it on twin "
            "runs (python -m nser.generate), or use model.context=none for these runs."
        )
    df = read_table(run)
    missing = [c for c in ("frame", *VIEW_COLUMNS) if c not in df.columns]
    if missing:
        raise DataError(
            f"the frame table of {run} has no column(s) {missing}: a splitter told the heading "
            "(model.context=told) needs each frame's drone yaw, gimbal tilt and car heading. "
            "Train it on twin runs (python -m nser.generate), or use model.context=none."
        )
    views = run_views(run, meta)  # the frames' cameras, as the perception evaluation reads them
    return {name: v.nose() for name, v in views.items() if v.car_heading is not None}


def index_frames(
    runs: Sequence[Path], min_mask_pixels: int = 20, told: bool = False
) -> list[SplitterFrame]:
    """The usable frames of ``runs``: a part map, its image, and a car of ``min_mask_pixels``;
    ``told``: also the frame's :class:`NoseView` (frames without a finite one are skipped)."""
    frames: list[SplitterFrame] = []
    for run in runs:
        views = nose_views(run) if told else None
        parts_dir = run / "parts"
        if not parts_dir.is_dir():
            raise DataError(
                f"run folder {run} has no parts/ (front/back labels), so the mask splitter "
                "cannot train on it. Label its frames with `python -m nser.annotate` or remove "
                "it from the splitter sources."
            )
        images = {p.stem: p for p in (run / "images").iterdir() if p.suffix in (".jpg", ".png")}
        counts = _car_pixels(run)
        for part in sorted(parts_dir.glob("*.png")):
            image = images.get(part.stem)
            if image is None:
                raise DataError(
                    f"{part} has no matching frame images/{part.stem}.jpg|png in {run}; the run "
                    "is damaged. Regenerate or re-annotate it."
                )
            mask = run / "masks" / part.name
            mask_path = mask if mask.is_file() else None
            if counts is not None and part.stem in counts:
                n = counts[part.stem]
            else:
                n = int(np.count_nonzero(_read_gray(mask_path or part)))
            view = None if views is None else views.get(part.stem)
            if n >= min_mask_pixels and (views is None or view is not None):
                frames.append(SplitterFrame(image, mask_path, part, view))
    return frames


def _read_gray(path: Path) -> np.ndarray:
    arr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if arr is None:
        raise DataError(f"{path} cannot be read as an image; the run is damaged. Regenerate it.")
    return arr if arr.ndim == 2 else arr[..., 0]


def load_frame(frame: SplitterFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(RGB uint8 H×W×3, mask bool H×W, parts uint8 H×W restricted to the mask)."""
    bgr = cv2.imread(str(frame.image), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DataError(f"{frame.image} cannot be read as an image; regenerate the run.")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)  # frames are stored as BGR files, nets see RGB
    parts = _read_gray(frame.parts)
    mask = (_read_gray(frame.mask) > 0) if frame.mask is not None else parts > 0
    if not (rgb.shape[:2] == mask.shape == parts.shape):
        raise DataError(
            f"{frame.image}, its mask and its part map differ in size "
            f"({rgb.shape[:2]}, {mask.shape}, {parts.shape}); the run is damaged."
        )
    return rgb, mask, np.where(mask, parts, 0).astype(np.uint8)


# ---------------------------------------------------------------------------------------------
# Dataset and DataModule
# ---------------------------------------------------------------------------------------------


def build_augmentation(vertical_flip: bool = False, keypoints: bool = False) -> Any:
    """Photometric + geometric augmentation applied jointly to image, mask and part map.

    Labels live in image space, so a horizontal flip keeps front as front; ``vertical_flip``
    adds the mirror across the car's length (principal-axis ROIs, whose side of that axis is
    arbitrary). The small affine
    (scale, shift, rotation) also stands in for the ROI jitter of a YOLO mask vs the ground truth.
    Hue shifts stay small: the car's colours are cues for its front. ``keypoints``: points
    (``xy``) follow the geometric transforms too; a told splitter's nose direction rides on two.
    """
    from nser._offline import ensure_offline

    ensure_offline()
    import albumentations as A

    return A.Compose(
        [
            A.HorizontalFlip(p=0.5),
            A.VerticalFlip(p=0.5 if vertical_flip else 0.0),
            A.Affine(
                scale=(0.9, 1.1),
                translate_percent=(-0.06, 0.06),
                rotate=(-10, 10),
                interpolation=cv2.INTER_LINEAR,
                mask_interpolation=cv2.INTER_NEAREST,
                border_mode=cv2.BORDER_CONSTANT,
                fill=0,
                fill_mask=0,
                p=0.5,
            ),
            A.RandomBrightnessContrast(brightness_limit=0.25, contrast_limit=0.25, p=0.5),
            A.ColorJitter(
                brightness=(0.9, 1.1),
                contrast=(0.9, 1.1),
                saturation=(0.7, 1.3),
                hue=(-0.04, 0.04),
                p=0.5,
            ),
            A.OneOf(
                [A.GaussianBlur(blur_limit=(3, 5), p=1.0), A.MotionBlur(blur_limit=(3, 7), p=1.0)],
                p=0.2,
            ),
            A.GaussNoise(std_range=(0.01, 0.05), p=0.2),
        ],
        additional_targets={"parts": "mask"},
        keypoint_params=A.KeypointParams(format="xy", remove_invisible=False)
        if keypoints
        else None,
    )


def _check_size(key: str, value: int) -> int:
    if int(value) < 16:
        raise ConfigError(f"{key}={value!r} must be at least 16 pixels.")
    return int(value)


def _check_full_size(value: Sequence[int] | None) -> tuple[int, int] | None:
    if value is None:
        return None
    v = tuple(int(x) for x in value)
    if len(v) != 2 or min(v) < 16:
        raise ConfigError(f"data.full_size={list(value)!r} must be [height, width], each >= 16.")
    return v  # type: ignore[return-value]


class SplitterDataset(Dataset):
    """Samples ``{"image": 3×H×W float 0..1, "mask": 1×H×W {0,1}, "target": 2×H×W (front,
    back)}``; in ``full`` mode without ``full_size`` all frames must share one size to batch."""

    def __init__(
        self,
        sources: str | Path | Sequence[str | Path],
        split: str | None = "train",
        input_mode: str = "full",
        roi_size: int = 128,
        roi_margin: float = 0.15,
        full_size: Sequence[int] | None = None,
        augment: bool = False,
        min_mask_pixels: int = 20,
        roi_align: str = "box",
        told: bool = False,
    ) -> None:
        check_choice("data.input_mode", input_mode, INPUT_MODES)
        check_choice("model.roi_align", roi_align, ROI_ALIGNS)
        self.told = bool(told)
        self.input_mode = input_mode
        self.roi_align = roi_align
        self.roi_size = _check_size("data.roi_size", roi_size)
        self.roi_margin = float(roi_margin)
        self.full_size = _check_full_size(full_size)
        self.runs = resolve_runs(sources, split)
        self.frames = index_frames(self.runs, max(int(min_mask_pixels), 1), self.told)
        self.augment = (
            build_augmentation(vertical_flip=roi_align == "principal", keypoints=self.told)
            if augment
            else None
        )

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        frame = self.frames[i]
        rgb, mask, parts = load_frame(frame)
        frame_hw, nose = mask.shape, None
        if frame.view is not None:
            nose = frame.view.direction(mask)
            if nose is None:  # a car above the horizon: no nose to tell; the frame's own axis
                nose = np.array([1.0, 0.0])
        rgb, mask, parts, roi = prepare_input(
            rgb,
            mask,
            self.input_mode,
            roi_size=self.roi_size,
            roi_margin=self.roi_margin,
            full_size=self.full_size,
            parts=parts,
            roi_align=self.roi_align,
        )
        mask = mask.astype(np.uint8)
        if nose is not None:
            nose = input_direction(nose, roi, frame_hw, mask.shape)
        if self.augment is not None:
            extra = {}
            if nose is not None:  # the direction as two points, so flips and turns carry it
                c = np.array(mask.shape[::-1], np.float64) / 2.0
                extra["keypoints"] = np.stack([c, c + 8.0 * nose])
            out = self.augment(image=rgb, mask=mask, parts=parts, **extra)
            rgb, mask, parts = out["image"], out["mask"], out["parts"]
            parts = np.where(mask > 0, parts, 0)
            if nose is not None:
                k = np.asarray(out["keypoints"], np.float64)
                nose = _unit(k[1] - k[0])
        target = np.stack([parts == PART_FRONT, parts == PART_BACK]).astype(np.float32)
        item = {
            "image": torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1))).float() / 255.0,
            "mask": torch.from_numpy((mask > 0)[None].astype(np.float32)),
            "target": torch.from_numpy(target),
        }
        if nose is not None:
            item["direction"] = torch.from_numpy(nose)
        return item


class SplitterDataModule(L.LightningDataModule):
    """Train/val splitter data. ``val_sources`` None: the ``val`` runs of the dataset roots in
    ``train_sources`` (run folders named there directly are never reused for validation)."""

    dataset_class: type[Dataset] = SplitterDataset  # what setup() builds from the sources

    def __init__(
        self,
        train_sources: str | Sequence[str],
        val_sources: str | Sequence[str] | None = None,
        input_mode: str = "full",
        roi_size: int = 128,
        roi_margin: float = 0.15,
        full_size: Sequence[int] | None = None,
        batch_size: int = 8,
        num_workers: int = 0,
        augment: bool = True,
        min_mask_pixels: int = 20,
        roi_align: str = "box",
        told: bool = False,
    ) -> None:
        super().__init__()
        check_choice("data.input_mode", input_mode, INPUT_MODES)
        check_choice("model.roi_align", roi_align, ROI_ALIGNS)
        train_sources = [str(p) for p in _as_paths(train_sources)]  # plain, for the checkpoint
        if val_sources is not None:
            val_sources = [str(p) for p in _as_paths(val_sources)]
        full_size = None if full_size is None else [int(v) for v in full_size]
        self.save_hyperparameters()
        self.train_sources: list[str] = train_sources
        self.val_sources: list[str] | None = val_sources
        self.common = dict(
            input_mode=input_mode,
            roi_size=roi_size,
            roi_margin=roi_margin,
            full_size=full_size,
            min_mask_pixels=min_mask_pixels,
            roi_align=roi_align,
            told=bool(told),
        )
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.augment = bool(augment)
        self.train_set: SplitterDataset | None = None
        self.val_set: SplitterDataset | None = None

    def _val_sources(self) -> list[str]:
        if self.val_sources is not None:
            return self.val_sources
        return [s for s in self.train_sources if not _is_run(Path(s))]

    def setup(self, stage: str | None = None) -> None:
        if stage in (None, "fit") and self.train_set is None:
            self.train_set = self.dataset_class(
                self.train_sources, "train", augment=self.augment, **self.common
            )
            if len(self.train_set) == 0:
                raise DataError(
                    f"no training frames with a car mask and a part map in {self.train_sources} "
                    "(runs with split 'train'). Generate data with `python -m nser.generate`."
                )
        if stage in (None, "fit", "validate") and self.val_set is None:
            sources = self._val_sources()
            self.val_set = self.dataset_class(sources, "val", augment=False, **self.common)
            if len(self.val_set) == 0:
                raise DataError(
                    f"no validation frames with a car mask and a part map in {sources} (runs "
                    "with split 'val'). Generate val runs (generate.val_runs > 0) or set "
                    "val_sources to run folders."
                )

    def _loader(self, ds: Dataset, shuffle: bool) -> DataLoader:
        return DataLoader(
            ds,
            batch_size=self.batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            drop_last=False,
        )

    def train_dataloader(self) -> DataLoader:
        if self.train_set is None:
            self.setup("fit")
        return self._loader(self.train_set, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        if self.val_set is None:
            self.setup("validate")
        return self._loader(self.val_set, shuffle=False)
