"""Native-resolution tiles of the twin's YOLO-seg export, for training YOLO on a small CPU.

The car covers ≈ 2,000 of the frame's 640×360 pixels. Trained the usual way at ``imgsz=320`` the
frames are halved, and YOLO's masks (a quarter of the input's resolution) then cannot reach a
car-mask IoU of 0.9 even when perfect (measured on the quick val frames: ≈ 0.87 at 320, 0.92 at
480, 0.945 at 640). Training on ``tile``×``tile`` crops at the frame's own scale costs what
training at ``imgsz=tile`` costs, and the fully convolutional network then segments whole frames
at ``imgsz=640`` (native scale) at inference. Tiles are an option (``yolo.train_tile``); on a GPU
``preset=paper`` trains on whole frames at 640 as the paper does.
"""

from __future__ import annotations

import logging
import shutil
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import yaml

from nser.core.errors import DataError
from nser.core.io import atomic_write_text
from nser.data.runs import CLASS_NAMES, yolo_label

log = logging.getLogger(__name__)


def tile_origin(
    mask: np.ndarray, tile: int, rng: np.random.Generator, around_car: bool
) -> tuple[int, int]:
    """Top-left corner (x, y) of a ``tile``-sided crop: holding the car's whole box at a random
    place when ``around_car`` (and a car is there), anywhere in the frame otherwise."""
    h, w = mask.shape
    x_hi, y_hi = max(0, w - tile), max(0, h - tile)
    ys, xs = np.nonzero(mask)
    if around_car and len(xs):
        # the corner range that keeps [x0, x1] inside the tile, clipped to the frame
        x_lo_c, x_hi_c = max(0, xs.max() + 1 - tile), min(x_hi, xs.min())
        y_lo_c, y_hi_c = max(0, ys.max() + 1 - tile), min(y_hi, ys.min())
        if x_lo_c <= x_hi_c and y_lo_c <= y_hi_c:
            return int(rng.integers(x_lo_c, x_hi_c + 1)), int(rng.integers(y_lo_c, y_hi_c + 1))
    return int(rng.integers(0, x_hi + 1)), int(rng.integers(0, y_hi + 1))


def _images(entries: str | Sequence[str]) -> list[Path]:
    """The image files an ultralytics split lists (one entry or several): folders of images or
    ``.txt`` listings."""
    out: list[Path] = []
    for e in map(Path, [entries] if isinstance(entries, str) else entries):
        if e.suffix == ".txt":
            out += [Path(line) for line in e.read_text().split() if line]
        else:
            out += sorted(e.glob("*.*"))
    return out


def _tile_split(
    entries: str | Sequence[str], dst: Path, tile: int, per_frame: int, rng: np.random.Generator
) -> int:
    """Write the tiles of every frame ``entries`` list into ``dst/{images,labels}``."""
    (dst / "images").mkdir(parents=True)
    (dst / "labels").mkdir()
    n = 0
    for i, img in enumerate(_images(entries)):
        mask_path = img.parent.parent / "masks" / f"{img.stem}.png"
        rgb = cv2.imread(str(img))
        mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
        if rgb is None or mask is None:
            raise DataError(
                f"YOLO tiles need each frame's image and car mask: {img} or {mask_path} is "
                "missing or unreadable; regenerate the run with `python -m nser.generate`."
            )
        h, w = mask.shape
        if min(h, w) < tile:
            raise DataError(
                f"yolo.train_tile={tile} is larger than the frames of {img.parent} ({w}×{h}); "
                "choose a tile no larger than the frame's short side."
            )
        for k in range(per_frame):
            x, y = tile_origin(mask > 0, tile, rng, around_car=k == 0)
            name = f"{i:06d}_{k}"
            cv2.imwrite(
                str(dst / "images" / f"{name}.jpg"),
                rgb[y : y + tile, x : x + tile],
                [cv2.IMWRITE_JPEG_QUALITY, 95],
            )
            (dst / "labels" / f"{name}.txt").write_text(
                yolo_label(mask[y : y + tile, x : x + tile] > 0)
            )
            n += 1
    return n


def write_yolo_tiles(
    dataset_yaml: Path, out: Path, tile: int, per_frame: int = 2, seed: int = 0
) -> Path:
    """A tiled copy of an ultralytics dataset yaml's splits under ``out`` and its yaml.

    Train frames give ``per_frame`` tiles (the first around the car, the rest anywhere: views
    with the car cut or absent); val frames one tile around the car, so ultralytics' per-epoch
    validation sees the scale it trains at. Written to a temporary folder, then renamed; an
    existing complete copy is reused (same inputs, same seed)."""
    if tile < 32 or tile % 32:
        raise DataError(f"yolo.train_tile={tile!r} must be a multiple of 32 (YOLO's stride).")
    if per_frame < 1:
        raise DataError(f"yolo.tiles_per_frame={per_frame!r} must be >= 1.")
    doc = yaml.safe_load(Path(dataset_yaml).read_text())
    root = Path(out) / f"tiles{tile}x{per_frame}-s{seed}"
    yaml_path = root / "dataset.yaml"
    if yaml_path.is_file():
        return yaml_path
    tmp = root.with_name(root.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    rng = np.random.default_rng(seed)
    n_train = _tile_split(doc["train"], tmp / "train", tile, per_frame, rng)
    n_val = _tile_split(doc["val"], tmp / "val", tile, 1, rng)
    tiled = {
        "path": str(root.resolve()),
        "train": [str((root / "train" / "images").resolve())],
        "val": [str((root / "val" / "images").resolve())],
        "names": dict(CLASS_NAMES),
    }
    atomic_write_text(tmp / "dataset.yaml", yaml.safe_dump(tiled, sort_keys=False))
    tmp.rename(root)
    log.info("YOLO tiles %d×%d: %d train, %d val under %s", tile, tile, n_train, n_val, root)
    return yaml_path
