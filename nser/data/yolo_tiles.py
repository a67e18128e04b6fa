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


CUT_KEEP = (0.25, 0.85)  # share of the car box's extent a cutting tile keeps, across the cut


def _cut_origin(
    xs: np.ndarray, ys: np.ndarray, w: int, h: int, tile: int, rng: np.random.Generator
) -> tuple[int, int] | None:
    """A corner whose tile side crosses the car's box, keeping a random ``CUT_KEEP`` share of
    it inside (the car a frame's edge cuts, as flights meet it while turning); the other axis
    holds the box where it fits. None where no side can cut it inside the frame."""
    box = ((int(xs.min()), int(xs.max()) + 1, w), (int(ys.min()), int(ys.max()) + 1, h))
    for side in rng.permutation(4):
        axis, far = divmod(int(side), 2)  # axis 0: x, 1: y; far: the tile's right/bottom side
        lo, hi, size = box[axis]
        keep = int(round(rng.uniform(*CUT_KEEP) * (hi - lo)))
        o = lo + keep - tile if far else hi - keep
        if not 0 <= o <= size - tile or keep < 1:
            continue
        olo, ohi, osize = box[1 - axis]
        c_lo, c_hi = max(0, ohi - tile), min(osize - tile, olo)
        other = (
            int(rng.integers(c_lo, c_hi + 1))
            if c_lo <= c_hi
            else int(rng.integers(0, max(0, osize - tile) + 1))
        )
        return (o, other) if axis == 0 else (other, o)
    return None


def tile_origin(
    mask: np.ndarray,
    tile: int,
    rng: np.random.Generator,
    around_car: bool,
    cut: bool = False,
) -> tuple[int, int]:
    """Top-left corner (x, y) of a ``tile``-sided crop: holding the car's whole box at a random
    place when ``around_car`` (and a car is there), across the car so that a tile side cuts it
    when ``cut`` as well, anywhere in the frame otherwise."""
    h, w = mask.shape
    x_hi, y_hi = max(0, w - tile), max(0, h - tile)
    ys, xs = np.nonzero(mask)
    if around_car and len(xs) and cut:
        origin = _cut_origin(xs, ys, w, h, tile, rng)
        if origin is not None:
            return origin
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
    entries: str | Sequence[str],
    dst: Path,
    tile: int,
    per_frame: int,
    rng: np.random.Generator,
    cut_share: float = 0.0,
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
            cut = k == 0 and cut_share > 0 and rng.random() < cut_share
            x, y = tile_origin(mask > 0, tile, rng, around_car=k == 0, cut=cut)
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
    dataset_yaml: Path,
    out: Path,
    tile: int,
    per_frame: int = 2,
    seed: int = 0,
    cut_share: float = 0.0,
) -> Path:
    """A tiled copy of an ultralytics dataset yaml's splits under ``out`` and its yaml.

    Train frames give ``per_frame`` tiles (the first around the car, the rest anywhere: views
    with the car cut or absent); a ``cut_share`` of the first tiles lie across the car so that a
    tile side cuts it (the car a frame's edge cuts). Val frames give one tile holding the car,
    so ultralytics' per-epoch validation sees the scale it trains at. Written to a temporary
    folder, then renamed; an existing complete copy is reused (same inputs, same seed)."""
    if tile < 32 or tile % 32:
        raise DataError(f"yolo.train_tile={tile!r} must be a multiple of 32 (YOLO's stride).")
    if per_frame < 1:
        raise DataError(f"yolo.tiles_per_frame={per_frame!r} must be >= 1.")
    if not 0.0 <= cut_share <= 1.0:
        raise DataError(f"yolo.cut_tiles={cut_share!r} must lie in [0, 1] (a share of tiles).")
    doc = yaml.safe_load(Path(dataset_yaml).read_text())
    cut_tag = f"-cut{cut_share:g}" if cut_share else ""
    root = Path(out) / f"tiles{tile}x{per_frame}-s{seed}{cut_tag}"
    yaml_path = root / "dataset.yaml"
    if yaml_path.is_file():
        return yaml_path
    tmp = root.with_name(root.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    rng = np.random.default_rng(seed)
    n_train = _tile_split(doc["train"], tmp / "train", tile, per_frame, rng, cut_share)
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
