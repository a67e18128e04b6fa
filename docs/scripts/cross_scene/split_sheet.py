"""A picture sheet of mask splitters on the same frames, given the true car mask (docs/results.md).

    python docs/scripts/cross_scene/split_sheet.py OUT.jpg RUN FRAMES NAME=CKPT [NAME=CKPT ...]

RUN is a run folder with images and part maps, FRAMES a comma list of frame indices. Rows: the
frame (cropped round the car, 2×), the true part map, then one row per splitter (red front,
blue back), each labelled with its NAME. A splitter told the heading (model.context=told) is told
each frame's nose from the run's table.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from nser.core.io import atomic_write_bytes
from nser.data.splitter_data import nose_views
from nser.geometry.obb import PART_BACK, PART_FRONT
from nser.perception.splitter import SplitterPredictor

HALF = (40, 50)  # crop half-size (rows, cols) round the mask centroid, pixels


def colour(part: np.ndarray) -> np.ndarray:
    out = np.zeros((*part.shape, 3), np.uint8)
    out[part == PART_FRONT] = (0, 0, 255)
    out[part == PART_BACK] = (255, 0, 0)
    return out


def crop(img: np.ndarray, centre: tuple[int, int]) -> np.ndarray:
    (cy, cx), (hy, hx) = centre, HALF
    pad = cv2.copyMakeBorder(img, hy, hy, hx, hx, cv2.BORDER_CONSTANT)
    return cv2.resize(
        pad[cy : cy + 2 * hy, cx : cx + 2 * hx], None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST
    )


def label(tile: np.ndarray, text: str) -> np.ndarray:
    cv2.putText(tile, text, (4, 14), 0, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return tile


def main() -> None:
    out, run, frames = (
        Path(sys.argv[1]),
        Path(sys.argv[2]),
        [int(i) for i in sys.argv[3].split(",")],
    )
    models = [a.split("=", 1) for a in sys.argv[4:]]
    shots = []
    for i in frames:
        bgr = cv2.imread(str(run / "images" / f"{i:06d}.jpg"))
        truth = cv2.imread(str(run / "parts" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        ys, xs = np.nonzero(truth)
        shots.append((bgr, truth, (int(ys.mean()), int(xs.mean()))))
    rows = [
        [label(crop(b, c), f"frame {i}") for (b, _, c), i in zip(shots, frames, strict=True)],
        [label(crop(colour(t), c), "truth") for _, t, c in shots],
    ]
    views = nose_views(run)
    for name, ckpt in models:
        sp = SplitterPredictor(ckpt)
        tiles = []
        for (b, t, c), i in zip(shots, frames, strict=True):
            nose = (views[f"{i:06d}"].direction(t > 0),) if sp.told else ()
            tiles.append(
                label(crop(colour(sp.predict(b[..., ::-1].copy(), t > 0, *nose)), c), name)
            )
        rows.append(tiles)
    sheet = np.concatenate([np.concatenate(r, 1) for r in rows], 0)
    ok, buf = cv2.imencode(".jpg", sheet, [cv2.IMWRITE_JPEG_QUALITY, 90])
    atomic_write_bytes(out, buf.tobytes())
    print(out, sheet.shape)


if __name__ == "__main__":
    main()
