"""A picture sheet of randomised scenes: the first frame of each run, its part map painted on it
below (front magenta, back green), three runs a row.

python docs/scripts/user_scene/random_sheet.py DATA_DIR OUT.png [WIDTH]
(DATA_DIR: a ``python -m nser.generate`` output folder; WIDTH: a tile's width, default 256)."""

import sys
from pathlib import Path

import cv2
import numpy as np

from nser.data.ground_truth import read_run
from nser.geometry.obb import PART_BACK, PART_FRONT

COLOURS = {PART_FRONT: (255, 0, 255), PART_BACK: (0, 200, 0)}  # BGR


def tile_pair(run: Path, width: int) -> np.ndarray:
    t = next(t for t in read_run(run) if t.part_path is not None)
    img = cv2.imread(str(t.image))
    parts = cv2.imread(str(t.part_path), cv2.IMREAD_UNCHANGED)
    painted = img.copy()
    for part, colour in COLOURS.items():
        painted[parts == part] = colour
    h = round(img.shape[0] * width / img.shape[1])
    return np.concatenate(
        [cv2.resize(x, (width, h), interpolation=cv2.INTER_AREA) for x in (img, painted)]
    )


def main() -> None:
    data, out = Path(sys.argv[1]), sys.argv[2]
    width = int(sys.argv[3]) if len(sys.argv) > 3 else 256
    tiles = [tile_pair(r, width) for r in sorted((data / "runs").iterdir()) if r.is_dir()]
    while len(tiles) % 3:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i : i + 3], 1) for i in range(0, len(tiles), 3)]
    cv2.imwrite(out, np.concatenate(rows, 0))


if __name__ == "__main__":
    main()
